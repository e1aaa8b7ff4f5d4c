"""The dataset a trainer reads: ``--dataset.*`` of ``lerobot-dough train`` and ``lerobot-dough pretrain``.

Both trainers open their data the same way, so the option block and the opening live here, below either of
them (the pre-training does not need the IQL trainer).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import OBS_GOAL
from lerobot_dough.dataset.loading import load_dough_dataset


@dataclass
class FastDatasetConfig:
    #: Dataset repo id (``user/name``), as in ``lerobot-train --dataset.repo_id``.
    repo_id: str = "local/dough"
    #: Local dataset folder (LeRobot v3 layout); None = the LeRobot home / Hub cache.
    root: str | None = None
    #: Train on these episodes only (default: all of them).
    episodes: list[int] | None = None


def open_dataset(repo_id: str, root: str | Path | None, episodes: list[int] | None = None) -> LeRobotDataset:
    """A training dataset; a dough dataset (one declaring a goal column) is checked against the dough schema
    first, so that a wrong goal width, a damaged file or a missing ``meta/info.json`` is named, not hit later."""
    if root is not None:
        info = Path(root) / "meta" / "info.json"
        try:
            features = json.loads(info.read_text()).get("features", {}) if info.is_file() else None
        except (ValueError, UnicodeDecodeError):
            features = None  # damaged: load_dough_dataset says how
        if features is None or OBS_GOAL in features:
            return load_dough_dataset(repo_id, root=root, episodes=episodes)
    return LeRobotDataset(repo_id, root=root, episodes=episodes)
