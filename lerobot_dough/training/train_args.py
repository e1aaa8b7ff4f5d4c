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

from lerobot_dough.utils.configs import read_config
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
    return read_config(path)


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
    keeps it until parsing is done). The flags are found as LeRobot's own parser finds ``--policy.path``.
    """
    from lerobot.configs.parser import filter_arg, parse_arg

    tmp: tempfile.TemporaryDirectory | None = None
    if (policy_type := parse_arg("policy.type", argv)) is not None:
        _check_type(policy_type, "--policy.type")
        argv = filter_arg("policy.type", argv)
    if (config_path := parse_arg("config_path", argv)) is not None:
        path = Path(config_path)
        data = translate_config(_load(path), f"--config_path={path}")
        tmp = tempfile.TemporaryDirectory(prefix="dough-train-config-")
        translated = Path(tmp.name) / "train_config.json"
        translated.write_text(json.dumps(data))
        argv = [f"--config_path={translated}", *filter_arg("config_path", argv)]
    return list(argv), tmp
