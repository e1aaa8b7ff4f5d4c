"""Episode-level train/test splits and the keyframe evaluation set (thesis 5.3).

The split is stored next to the dataset as ``meta/dough_splits.json`` so that every consumer (training, the
world-model evaluation, the experiment pipeline) uses the same held-out episodes. The thesis holds out 20 test
episodes of about 116; smaller datasets hold out the same fraction (at least one episode), stratified by goal
(the task string) so each goal is represented.

Keyframes are frames whose action is semantically clear (a dent, a cut, a grip), flagged by the scripted
demonstrator in the ``keyframe`` column. :func:`keyframe_set` returns them plus random-resize-cropped copies
(torchvision ``RandomResizedCrop`` parameters) with the action and state re-expressed in the crop's normalised
image coordinates, for measuring a policy's action error under pixel shifts during training.
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset
from torchvision.transforms import InterpolationMode, RandomResizedCrop
from torchvision.transforms import functional as TF

from lerobot_dough.constants import ACTION, KEYFRAME, OBS_GOAL, OBS_IMAGE, OBS_IOU, OBS_STATE, REWARD

logger = logging.getLogger(__name__)

SPLITS_FILE = "meta/dough_splits.json"
#: The thesis's dataset: 116 episodes (7250 transitions) of which 20 are held out.
THESIS_EPISODES: int = 116
THESIS_TEST_EPISODES: int = 20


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


def keyframe_indices(ds: LeRobotDataset, episodes: list[int] | None = None) -> list[int]:
    """Dataset row indices of the frames flagged ``keyframe`` (optionally only in ``episodes``)."""
    if KEYFRAME not in ds.features:
        raise KeyError(f"dataset has no {KEYFRAME!r} column")
    cols = ds.hf_dataset.select_columns([KEYFRAME, "episode_index"]).with_format("numpy")[:]
    mask = np.asarray(cols[KEYFRAME]).reshape(-1).astype(bool)
    if episodes is not None:
        mask &= np.isin(np.asarray(cols["episode_index"]).reshape(-1), episodes)
    return np.flatnonzero(mask).tolist()


def _crop_xy(vec: torch.Tensor, i: int, j: int, h: int, w: int, height: int, width: int) -> torch.Tensor:
    """Re-express the normalised x, y of an action/state in the crop's normalised coordinates."""
    out = vec.clone()
    out[0] = (vec[0] * width - j) / w
    out[1] = (vec[1] * height - i) / h
    return out


def keyframe_set(
    ds: LeRobotDataset,
    n_crops: int = 4,
    seed: int = 0,
    episodes: list[int] | None = None,
    scale: tuple[float, float] = (0.8, 1.0),
    ratio: tuple[float, float] = (3 / 4, 4 / 3),
) -> dict[str, torch.Tensor]:
    """Keyframes and ``n_crops`` random-resize-cropped copies of each, as stacked tensors.

    Keys: ``observation.image`` (N, 3, H, W) float in [0, 1], ``observation.state``, ``observation.goal``,
    ``action`` (absolute, in the crop's coordinates), ``observation.iou``, ``next.reward``, ``crop`` (N, 4)
    normalised ``(top, left, height, width)`` (``(0, 0, 1, 1)`` for the originals), ``is_crop`` (N,) bool and
    ``index`` (N,) the source row. ``episodes=None`` uses the test split if ``meta/dough_splits.json`` exists.
    """
    if n_crops < 0:
        raise ValueError(f"n_crops must be >= 0, got {n_crops}")
    if episodes is None and (Path(ds.root) / SPLITS_FILE).exists():
        episodes = load_splits(ds.root)["test"]
    rows = keyframe_indices(ds, episodes)
    if not rows:
        raise ValueError("the dataset has no keyframes in the selected episodes (keyframe column all False)")
    torch_state = torch.random.get_rng_state()
    out: dict[str, list[torch.Tensor]] = defaultdict(list)
    try:
        torch.manual_seed(seed)  # RandomResizedCrop.get_params draws from the global generator
        for row in rows:
            item = ds[row]
            img = item[OBS_IMAGE]
            height, width = img.shape[-2:]
            for k in range(n_crops + 1):
                if k == 0:
                    i, j, h, w = 0, 0, height, width
                    crop_img = img
                else:
                    i, j, h, w = RandomResizedCrop.get_params(img, scale=list(scale), ratio=list(ratio))
                    crop_img = TF.resized_crop(
                        img,
                        i,
                        j,
                        h,
                        w,
                        [height, width],
                        interpolation=InterpolationMode.BILINEAR,
                        antialias=True,
                    )
                out[OBS_IMAGE].append(crop_img)
                out[OBS_STATE].append(_crop_xy(item[OBS_STATE], i, j, h, w, height, width))
                out[ACTION].append(_crop_xy(item[ACTION], i, j, h, w, height, width))
                out[OBS_GOAL].append(item[OBS_GOAL])
                out[OBS_IOU].append(item[OBS_IOU].reshape(()))
                out[REWARD].append(item[REWARD].reshape(()))
                out["crop"].append(torch.tensor([i / height, j / width, h / height, w / width]))
                out["is_crop"].append(torch.tensor(k > 0))
                out["index"].append(torch.tensor(row))
    finally:
        torch.random.set_rng_state(torch_state)
    return {key: torch.stack(values) for key, values in out.items()}
