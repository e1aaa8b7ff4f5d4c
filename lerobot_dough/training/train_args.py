"""``lerobot-train``'s conventions for ``lerobot-dough train``: ``--policy.type=iql`` and its config files.

The fast trainer's ``policy`` is always IQL, so ``--policy.type`` (and ``policy.type`` in a config file) is
accepted when it names IQL and refused otherwise. A ``lerobot-train`` config file is translated: the keys both
trainers share keep their meaning, the ``lerobot-train``-only ones (env, wandb, optimizer, ...) are named in one
log line and dropped, and anything else is left for the parser to reject by name.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import tempfile
from pathlib import Path
from typing import Any

from lerobot_dough.utils.errors import DoughUserError

log = logging.getLogger(__name__)

POLICY_TYPE = "iql"


def _check_type(value: Any, where: str) -> None:
    if str(value) != POLICY_TYPE:
        raise DoughUserError(
            f"{where}={value!r}: `lerobot-dough train` trains IQL only ({where}={POLICY_TYPE}); train other "
            "policies with `lerobot-train`"
        )


def _field_names(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _lerobot_train_only() -> tuple[set[str], set[str]]:
    """Top-level and dataset keys of ``lerobot-train``'s config that the fast trainer has no use for."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig

    return (
        _field_names(TrainPipelineConfig) - _field_names(FastTrainConfig),
        _field_names(DatasetConfig) - _field_names(FastDatasetConfig),
    )


def _load(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise DoughUserError(f"--config_path={path}: no such file")
    text = path.read_text()
    try:
        if path.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except ValueError as err:  # json.JSONDecodeError and yaml.YAMLError both derive from ValueError
        raise DoughUserError(
            f"--config_path={path}: not valid {path.suffix.lstrip('.') or 'JSON'} ({err})"
        ) from None
    if not isinstance(data, dict):
        raise DoughUserError(f"--config_path={path}: the file must hold a mapping of settings")
    return data


def translate_config(data: dict[str, Any], where: str) -> dict[str, Any]:
    """A fast-trainer config from a fast-trainer or ``lerobot-train`` one (a copy; ``data`` is not changed)."""
    data = json.loads(json.dumps(data))
    policy = data.get("policy")
    if isinstance(policy, dict) and "type" in policy:
        _check_type(policy.pop("type"), f"{where}: policy.type")
    top_only, dataset_only = _lerobot_train_only()
    dropped = sorted(k for k in data if k in top_only)
    dataset = data.get("dataset")
    if isinstance(dataset, dict):
        dropped += sorted(f"dataset.{k}" for k in dataset if k in dataset_only)
        for k in dataset_only:
            dataset.pop(k, None)
    for k in top_only:
        data.pop(k, None)
    if dropped:
        log.info(
            "%s: lerobot-train settings the fast trainer does not use, ignored: %s", where, ", ".join(dropped)
        )
    return data


def normalize_args(argv: list[str]) -> tuple[list[str], tempfile.TemporaryDirectory | None]:
    """``argv`` with ``--policy.type`` checked and removed and a ``--config_path`` file translated.

    Returns the arguments for the parser and the temporary folder holding a translated config (the caller
    keeps it until parsing is done).
    """
    out: list[str] = []
    tmp: tempfile.TemporaryDirectory | None = None
    args = iter(argv)
    for arg in args:
        key, eq, value = arg.partition("=")
        if key in ("--policy.type", "--config_path") and not eq:
            value = next(args, "")  # the "--flag value" form
        if key == "--policy.type":
            _check_type(value, "--policy.type")
            continue
        if key == "--feature_cache_dir":  # its earlier name
            out.append(f"--cache_dir{eq}{value}")
            continue
        if key == "--config_path":
            path = Path(value)
            data = translate_config(_load(path), f"--config_path={path}")
            tmp = tempfile.TemporaryDirectory(prefix="dough-train-config-")
            translated = Path(tmp.name) / "train_config.json"
            translated.write_text(json.dumps(data))
            out.append(f"--config_path={translated}")
            continue
        out.append(arg)
    return out, tmp
