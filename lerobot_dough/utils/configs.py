"""Loading the packaged configs: each preset is a YAML file whose keys are the fields of a config dataclass.

The files live in ``lerobot_dough/configs/<kind>/<name>.yaml`` (``CONFIGS_DIR``), the one source of the
experiment, collect and simulator presets. They are decoded with draccus, as ``--config_path`` files are, so a
field added to the dataclass is a line in the file, and an unknown or missing key is an error naming the file.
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


def read_config(path: Path) -> dict[str, Any]:
    """A YAML config file as a mapping (a file that holds no mapping is an error naming it)."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise DoughUserError(f"cannot read the config file {path}: {err}") from None
    if not isinstance(data, dict):
        raise DoughUserError(f"the config file {path} holds no mapping of settings")
    return data


def decode_config[T](cls: type[T], data: dict[str, Any], source: Path) -> T:
    """``data`` as a ``cls`` (draccus's decoding: types checked, defaults filled); errors name ``source``."""
    import draccus
    from draccus.utils import DecodingError, ParsingError

    try:
        return draccus.decode(cls, data)
    except (ParsingError, ValueError, TypeError) as err:
        # draccus wraps what the dataclass itself refuses ("Couldn't instantiate ..."): name that instead.
        cause = err if isinstance(err, DecodingError) or err.__cause__ is None else err.__cause__
        raise DoughUserError(f"{source}: {cause}") from None


def load_presets[T](kind: str, cls: type[T]) -> dict[str, T]:
    """Every packaged config of ``kind`` decoded as ``cls``, by name (the file's stem)."""
    presets = {}
    for name in config_names(kind):
        path = config_file(kind, name)
        presets[name] = decode_config(cls, read_config(path), path)
    if not presets:
        raise DoughUserError(f"no {kind} presets in {CONFIGS_DIR / kind}: the package is incomplete")
    return presets
