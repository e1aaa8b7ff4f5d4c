"""Loading the packaged configs: each preset is a YAML file whose keys are the fields of a config dataclass.

The files live in ``lerobot_dough/configs/<kind>/<name>.yaml`` (``CONFIGS_DIR``), the one source of the
experiment, collect and simulator presets. They are read and decoded with draccus, as ``--config_path`` files
are (so ``!include other.yaml`` and ``<<: !include other.yaml`` share a block between files), a field added to
the dataclass is a line in the file, and an unknown or missing key is an error naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lerobot_dough.constants import CONFIGS_DIR
from lerobot_dough.utils.errors import DoughUserError


def config_file(kind: str, name: str) -> Path:
    """The path of packaged config ``<kind>/<name>.yaml`` (it may not exist: see :func:`config_names`)."""
    return CONFIGS_DIR / kind / f"{name}.yaml"


def config_names(kind: str) -> list[str]:
    """The names of the packaged configs of one kind (``experiment``, ``collect``, ``sim``, ...), sorted."""
    return sorted(p.stem for p in (CONFIGS_DIR / kind).glob("*.yaml"))


def read_config(path: Path | str) -> dict[str, Any]:
    """A YAML or JSON config file as a mapping, read as draccus reads ``--config_path`` (its ``!include``
    included); a missing or malformed file, or one that holds no mapping, is an error naming it."""
    from draccus.cfgparsing import load_config
    from draccus.utils import ParsingError

    path = Path(path)
    try:
        with path.open(encoding="utf-8") as stream:
            data = load_config(stream, file=path)
    except OSError as err:
        raise DoughUserError(f"cannot read the config file {path}: {err.strerror or err}") from None
    except ParsingError as err:  # draccus wraps the YAML / JSON parser's message
        raise DoughUserError(f"the config file {path} is not valid {_kind(path)}: {err.__cause__}") from None
    if not isinstance(data, dict):
        raise DoughUserError(f"the config file {path} holds no mapping of settings")
    return data


def _kind(path: Path) -> str:
    return "JSON" if path.suffix == ".json" else "YAML"


def decode_config[T](cls: type[T], data: dict[str, Any], source: Path | str) -> T:
    """``data`` as a ``cls`` (draccus's decoding: types checked, defaults filled); errors name ``source``."""
    import draccus
    from draccus.utils import DecodingError, ParsingError

    try:
        return draccus.decode(cls, data)
    except (ParsingError, ValueError, TypeError) as err:
        # draccus wraps what the dataclass itself refuses ("Couldn't instantiate ..."): name that instead.
        cause = err if isinstance(err, DecodingError) or err.__cause__ is None else err.__cause__
        while not isinstance(cause, DecodingError) and isinstance(cause.__cause__, ValueError):
            cause = cause.__cause__  # a nested config's own refusal, wrapped once per level
        raise DoughUserError(f"{source}: {cause}") from None


def load_config[T](kind: str, name: str, cls: type[T]) -> T:
    """Packaged config ``<kind>/<name>.yaml`` decoded as ``cls``."""
    path = config_file(kind, name)
    return decode_config(cls, read_config(path), path)


def load_presets[T](kind: str, cls: type[T]) -> dict[str, T]:
    """Every packaged config of ``kind`` decoded as ``cls``, by name (the file's stem)."""
    presets = {name: load_config(kind, name, cls) for name in config_names(kind)}
    if not presets:
        raise DoughUserError(f"no {kind} presets in {CONFIGS_DIR / kind}: the package is incomplete")
    return presets
