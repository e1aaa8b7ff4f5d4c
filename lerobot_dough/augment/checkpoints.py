"""U_theta and U_psi on disk: safetensors weights plus a JSON config, one pair per model.

A ``lerobot-dough train-world-model`` folder holds ``world_model.safetensors`` + ``world_model.json`` (U_theta)
and ``diffusion.safetensors`` + ``diffusion.json`` (U_psi). The JSON file is
``{"kind": ..., "format_version": 1, "config": {...}}``, the model config's fields (architecture, image size,
training-time crop and loss settings), enough to rebuild the module before the weights are loaded. Neither file
can run code when it is read, unlike a pickle.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from safetensors.torch import load_file, save_file

from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

#: Stems of the two models' files in a models folder (``<stem>.safetensors`` + ``<stem>.json``).
WORLD_MODEL = "world_model"
DIFFUSION = "diffusion"
WEIGHTS_SUFFIX = ".safetensors"
CONFIG_SUFFIX = ".json"
WORLD_MODEL_FILE = WORLD_MODEL + WEIGHTS_SUFFIX
DIFFUSION_FILE = DIFFUSION + WEIGHTS_SUFFIX
FORMAT_VERSION = 1

type Model = WorldModel | ReprojectionModel
_KINDS: dict[str, tuple[type[WorldModel] | type[ReprojectionModel], type]] = {
    WORLD_MODEL: (WorldModel, WorldModelConfig),
    DIFFUSION: (ReprojectionModel, DiffusionConfig),
}


def _kind_of(model: Model) -> str:
    for kind, (cls, _) in _KINDS.items():
        if isinstance(model, cls):
            return kind
    raise TypeError(f"not a world or re-projection model: {type(model).__name__}")


def _build(kind: str, config: dict, source: Path) -> Model:
    """An untrained model of ``kind`` from its config fields (JSON lists back to the config's tuples)."""
    if kind not in _KINDS:
        raise ValueError(f"{source} holds a {kind!r} model, not one of {sorted(_KINDS)}")
    cls, config_cls = _KINDS[kind]
    cfg = dict(config)
    cfg["channel_mults"] = tuple(cfg["channel_mults"])
    if cfg.get("crop_scale") is not None:
        cfg["crop_scale"] = tuple(cfg["crop_scale"])
    return cls(config_cls(**cfg))


def save_model(model: Model, path: str | Path) -> Path:
    """Write ``model`` as ``path`` (``.safetensors``, the weights) and the same stem's ``.json`` (its config);
    returns the weights' path."""
    weights = Path(path).with_suffix(WEIGHTS_SUFFIX)
    weights.parent.mkdir(parents=True, exist_ok=True)
    header = {"kind": _kind_of(model), "format_version": FORMAT_VERSION, "config": asdict(model.config)}
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(weights))
    weights.with_suffix(CONFIG_SUFFIX).write_text(json.dumps(header, indent=2) + "\n")
    return weights


def load_model(path: str | Path, kind: str | None = None) -> Model:
    """The model saved at ``path``: a ``.safetensors`` file (or its ``.json``) written by :func:`save_model`.
    ``kind`` (``"world_model"`` / ``"diffusion"``), when given, must match what the file holds."""
    path = Path(path)
    weights, config = path.with_suffix(WEIGHTS_SUFFIX), path.with_suffix(CONFIG_SUFFIX)
    missing = [str(p) for p in (weights, config) if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"no checkpoint at {path}: missing {', '.join(missing)}")
    header = json.loads(config.read_text())
    found = header.get("kind")
    if kind is not None and found != kind:
        raise ValueError(f"{config} holds a {found!r} model, not a {kind!r} one")
    if header.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{config}: unknown format_version {header.get('format_version')!r}")
    model = _build(found, header["config"], config)
    model.load_state_dict(load_file(str(weights)))
    return model


def model_file(folder: str | Path, stem: str) -> Path | None:
    """The file to load ``stem`` (``world_model`` / ``diffusion``) from in a models folder: its safetensors
    weights, or None."""
    candidate = Path(folder) / (stem + WEIGHTS_SUFFIX)
    return candidate if candidate.is_file() else None


def load_world_model(folder: str | Path) -> WorldModel:
    """U_theta from a ``train-world-model`` folder."""
    path = model_file(folder, WORLD_MODEL)
    if path is None:
        raise FileNotFoundError(
            f"no {WORLD_MODEL_FILE} in {folder}; train one with `lerobot-dough train-world-model`"
        )
    return load_model(path, WORLD_MODEL)  # type: ignore[return-value]


def load_diffusion(folder: str | Path, required_by: str | None = None) -> ReprojectionModel | None:
    """U_psi from a ``train-world-model`` folder; None when it has none, unless ``required_by`` names what needs
    it (then a FileNotFoundError saying so)."""
    path = model_file(folder, DIFFUSION)
    if path is None:
        if required_by is not None:
            raise FileNotFoundError(f"{required_by} needs {DIFFUSION_FILE} in {folder}")
        return None
    return load_model(path, DIFFUSION)  # type: ignore[return-value]
