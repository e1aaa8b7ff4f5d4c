"""Episode-level train/test splits and the keyframe rows (thesis 5.3).

The split is stored next to the dataset as ``meta/dough_splits.json`` so that every consumer (training, the
world-model evaluation, the experiment pipeline) uses the same held-out episodes. The thesis holds out 20 test
episodes of about 116; smaller datasets hold out the same fraction (at least one episode), stratified by goal
(the task string) so each goal is represented. :func:`choose_test_episodes` is the one rule by which both
trainers pick their test episodes: the flag, else this file, else the same fraction (``TEST_FRACTION``) drawn
with ``SPLIT_SEED``. ``collect`` writes the file; the experiment reads it.

Keyframes are frames whose action is semantically clear (a dent, a cut, a grip), flagged by the scripted
demonstrator in the ``keyframe`` column; :func:`keyframe_indices` finds their rows. The keyframe evaluation set
with cropped copies is ``augment.keyframes.keyframe_set`` (it crops with f_crop).
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import KEYFRAME
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

SPLITS_FILE = "meta/dough_splits.json"
#: The thesis's dataset: 116 episodes (7250 transitions) of which 20 are held out.
THESIS_EPISODES: int = 116
THESIS_TEST_EPISODES: int = 20
#: The trainers' hold-out without a split file or explicit test episodes: the thesis's share of test episodes,
#: drawn with one fixed seed, so that every training seed (and both trainers) holds out the same episodes.
TEST_FRACTION: float = THESIS_TEST_EPISODES / THESIS_EPISODES
SPLIT_SEED: int = 0


def _episode_tasks(ds: LeRobotDataset) -> dict[int, str]:
    """episode_index -> task string (the goal name) from the episode metadata."""
    meta = ds.meta
    if meta.episodes is None:
        meta.ensure_readable()
    out: dict[int, str] = {}
    for row in meta.episodes:
        tasks = row["tasks"]
        out[int(row["episode_index"])] = str(tasks[0] if isinstance(tasks, list | tuple) else tasks)
    return out


def num_test_episodes_for(num_episodes: int, num_test: int = THESIS_TEST_EPISODES) -> int:
    """``num_test`` for a thesis-sized dataset, the same fraction (at least 1) for smaller ones."""
    if num_episodes < 2:
        raise ValueError(f"a train/test split needs at least 2 episodes, the dataset has {num_episodes}")
    if num_episodes >= THESIS_EPISODES:
        return min(num_test, num_episodes - 1)
    return int(min(num_episodes - 1, max(1, round(num_episodes * num_test / THESIS_EPISODES))))


def make_splits(
    ds: LeRobotDataset,
    num_test: int | None = None,
    seed: int = 0,
    write: bool = True,
) -> dict[str, Any]:
    """Split ``ds``'s episodes into train/test, stratified by task, and (``write``) save ``meta/dough_splits.json``.

    ``num_test=None`` uses :func:`num_test_episodes_for`. Within each task the test share is proportional
    (largest remainder); every task with at least two episodes gets one test episode when ``num_test`` allows.
    """
    by_task: dict[str, list[int]] = defaultdict(list)
    for ep, task in sorted(_episode_tasks(ds).items()):
        by_task[task].append(ep)
    n = sum(len(v) for v in by_task.values())
    n_test = num_test_episodes_for(n) if num_test is None else int(num_test)
    if not 0 < n_test < n:
        raise ValueError(f"num_test must be in [1, {n - 1}] for {n} episodes, got {n_test}")

    rng = np.random.default_rng(seed)
    tasks = sorted(by_task)
    quota = {t: n_test * len(by_task[t]) / n for t in tasks}
    alloc = {t: int(np.floor(quota[t])) for t in tasks}
    # Give every goal with >= 2 episodes a test episode if the budget allows, then largest remainders.
    for t in sorted(tasks, key=lambda t: -len(by_task[t])):
        if alloc[t] == 0 and len(by_task[t]) >= 2 and sum(alloc.values()) < n_test:
            alloc[t] = 1
    for t in sorted(tasks, key=lambda t: quota[t] - alloc[t], reverse=True):
        if sum(alloc.values()) >= n_test:
            break
        if alloc[t] < len(by_task[t]) - 1:
            alloc[t] += 1
    # Tiny datasets (one episode per goal): hold out whole goals' single episodes if still short.
    for t in sorted(tasks, key=lambda t: quota[t] - alloc[t], reverse=True):
        if sum(alloc.values()) >= n_test:
            break
        if alloc[t] < len(by_task[t]):
            alloc[t] += 1
    test: list[int] = []
    for t in tasks:
        test += rng.choice(by_task[t], size=alloc[t], replace=False).tolist() if alloc[t] else []
    test = sorted(int(e) for e in test)
    train = sorted(e for t in tasks for e in by_task[t] if e not in set(test))
    splits = {
        "train": train,
        "test": test,
        "seed": seed,
        "stratified_by": "task",
        "test_by_task": {t: sorted(e for e in test if e in set(by_task[t])) for t in tasks},
    }
    if write:
        path = Path(ds.root) / SPLITS_FILE
        path.write_text(json.dumps(splits, indent=2))
        logger.info("wrote %s: %d train / %d test episodes", path, len(train), len(test))
    return splits


def load_splits(root: str | Path) -> dict[str, Any]:
    """Read ``meta/dough_splits.json`` (``{"train": [...], "test": [...], ...}``) with a clear error if absent."""
    path = Path(root) / SPLITS_FILE
    if not path.exists():
        raise FileNotFoundError(
            f"{path} not found; create it with lerobot_dough.dataset.splits.make_splits(ds)"
        )
    splits = json.loads(path.read_text())
    for key in ("train", "test"):
        if key not in splits or not isinstance(splits[key], list):
            raise ValueError(f"{path}: missing the {key!r} episode list")
    if set(splits["train"]) & set(splits["test"]):
        raise ValueError(
            f"{path}: train and test share episodes {sorted(set(splits['train']) & set(splits['test']))}"
        )
    return splits


def choose_test_episodes(
    episodes: Sequence[int],
    explicit: Sequence[int] | None = None,
    root: str | Path | None = None,
    fraction: float = 0.0,
    seed: int = 0,
) -> tuple[list[int], list[int], str]:
    """(train, test, where the test episodes came from): the one hold-out rule of every trainer.

    ``episodes`` are the episode indices the trainer has. The test episodes are, in this order:
    ``explicit`` (``--test_episodes``; an empty list holds out none); the split file
    ``meta/dough_splits.json`` under ``root`` (written by ``collect`` and the experiment pipeline, so world
    models and policies hold out the same episodes); else a seeded random ``fraction`` of them
    (``round(fraction * n)``, at least one and leaving one to train on; ``fraction=0`` holds out none).
    Random rather than the last ones: a recording's last episodes can all be one goal or one session. Test
    episodes the trainer does not have, or no training episode left, are refused.
    """
    if not 0.0 <= fraction < 1.0:
        raise DoughUserError(f"the test fraction must lie in [0, 1), got {fraction}")
    have = sorted({int(e) for e in episodes})
    if explicit is not None:
        test, source = sorted({int(e) for e in explicit}), "--test_episodes"
    elif root is not None and (Path(root) / SPLITS_FILE).is_file():
        test, source = sorted({int(e) for e in load_splits(root)["test"]}), SPLITS_FILE
    else:
        n = len(have)
        n_test = min(n - 1, max(1, round(fraction * n))) if fraction > 0 and n > 1 else 0
        perm = np.random.default_rng(seed).permutation(n)
        test, source = sorted(have[i] for i in perm[n - n_test :]), f"seeded {fraction:.0%} hold-out"
    bad = sorted(set(test) - set(have))
    if bad:
        contiguous = bool(have) and have == list(range(have[0], have[-1] + 1))
        held = f"{have[0]}..{have[-1]}" if contiguous else ", ".join(map(str, have[:10]))
        held += ", ..." if not contiguous and len(have) > 10 else ""
        raise DoughUserError(
            f"test episodes {bad} (from {source}) out of range: the dataset has {len(have)} episodes ({held})"
        )
    held_out = set(test)
    train = [e for e in have if e not in held_out]
    if not train:
        raise DoughUserError(f"no training episodes left after holding out the test episodes (from {source})")
    return train, test, source


def keyframe_indices(ds: LeRobotDataset, episodes: list[int] | None = None) -> list[int]:
    """Dataset row indices of the frames flagged ``keyframe`` (optionally only in ``episodes``)."""
    if KEYFRAME not in ds.features:
        raise KeyError(f"dataset has no {KEYFRAME!r} column")
    cols = ds.hf_dataset.select_columns([KEYFRAME, "episode_index"]).with_format("numpy")[:]
    mask = np.asarray(cols[KEYFRAME]).reshape(-1).astype(bool)
    if episodes is not None:
        mask &= np.isin(np.asarray(cols["episode_index"]).reshape(-1), episodes)
    return np.flatnonzero(mask).tolist()
