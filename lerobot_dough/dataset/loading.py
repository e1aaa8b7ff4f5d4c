"""Opening a dough dataset: roll back a crashed write, check the schema, load it, rebuild dropped side files.

The one way to read dough data (:func:`load_dough_dataset`); it sits above the schema, the journal and the side
files, which it brings together.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata

from lerobot_dough.constants import GOAL_WIDTH
from lerobot_dough.dataset.integrity import check_dataset_folder, raise_if_damaged
from lerobot_dough.dataset.journal import recover_interrupted_write, try_lock
from lerobot_dough.dataset.schema import validate_dough_dataset
from lerobot_dough.dataset.side_files import needs_restoring, restore_side_files

logger = logging.getLogger(__name__)


def load_dough_dataset(
    repo_id: str, root: str | Path | None = None, goal_width: int = GOAL_WIDTH, **kwargs: Any
) -> LeRobotDataset:
    """Load a dough dataset with ``LeRobotDataset`` after checking its schema (and repairing a crashed write).

    ``kwargs`` go to ``LeRobotDataset`` (``delta_timestamps``, ``episodes``, ``image_transforms``, ...).
    """
    if root is not None:
        # A recording killed while committing an episode leaves a journal; roll it back first.
        recover_interrupted_write(Path(root))
        check_dataset_folder(Path(root))  # before LeRobot, which would look a missing info.json up on the Hub
    try:
        meta = LeRobotDatasetMetadata(repo_id, root=root)
    except Exception as err:
        raise_if_damaged(root, "meta", err)
        raise
    validate_dough_dataset(meta, goal_width=goal_width)
    try:
        ds = LeRobotDataset(repo_id, root=root, **kwargs)
    except Exception as err:
        raise_if_damaged(root, "data", err)
        raise
    _restore_side_files(ds, kwargs)
    return ds


def _restore_side_files(ds: LeRobotDataset, kwargs: dict[str, Any]) -> None:
    """Rebuild the dough side files a stock tool dropped (``side_files.py``), unless a live recorder writes."""
    if not needs_restoring(ds):
        return
    with try_lock(Path(ds.root)) as lock:
        if lock is None:
            return  # a live recorder is adding episodes (and their records)
        full = LeRobotDataset(ds.repo_id, root=ds.root) if kwargs.get("episodes") is not None else ds
        try:
            restore_side_files(full)
        except OSError as err:  # e.g. a read-only copy: the dataset itself loads all the same
            logger.warning("could not rebuild the dough side files of %s: %s", ds.root, err)
