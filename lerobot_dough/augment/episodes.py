"""Whole episodes of a dough dataset as NumPy arrays, read from and written to LeRobot datasets.

Augmentations transform complete trajectories (their parameters are fixed per trajectory), so they work on
:class:`Episode` objects: every stored column of one episode, frame-aligned, including the terminal frame that
holds the final image (docs/design.md). Writing goes through ``LeRobotDataset.create`` with the *source's*
feature dict, so an augmented dataset always keeps the source's schema, bookkeeping columns included.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import (
    ACTION,
    DONE,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    REWARD,
)

logger = logging.getLogger(__name__)

#: Columns LeRobot fills in itself; never passed to ``add_frame``.
LEROBOT_DEFAULT_KEYS: frozenset[str] = frozenset(
    {"timestamp", "frame_index", "episode_index", "index", "task_index"}
)


@dataclass
class Episode:
    """One episode: ``frames[key]`` is an array with one row per frame (images HxWx3 uint8)."""

    index: int
    task: str
    frames: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return len(self.frames[ACTION])

    @property
    def images(self) -> np.ndarray:
        return self.frames[OBS_IMAGE]

    @property
    def states(self) -> np.ndarray:
        return self.frames[OBS_STATE]

    @property
    def actions(self) -> np.ndarray:
        return self.frames[ACTION]

    @property
    def goals(self) -> np.ndarray:
        return self.frames[OBS_GOAL]

    @property
    def rewards(self) -> np.ndarray:
        return self.frames[REWARD]

    def with_frames(self, **updates: np.ndarray) -> Episode:
        """A copy with some columns replaced (keys given with ``.`` replaced by ``__``)."""
        frames = dict(self.frames)
        for key, value in updates.items():
            frames[key.replace("__", ".")] = value
        return replace(self, frames=frames)


def feature_dict(ds: LeRobotDataset) -> dict[str, dict[str, Any]]:
    """The dataset's user features (LeRobot's own index/timestamp columns removed)."""
    return {k: dict(v) for k, v in ds.meta.features.items() if k not in LEROBOT_DEFAULT_KEYS}


def episode_bounds(ds: LeRobotDataset, episode_index: int) -> tuple[int, int]:
    eps = ds.meta.episodes
    if not 0 <= episode_index < len(eps):
        raise IndexError(f"episode {episode_index} out of range: the dataset has {len(eps)} episodes")
    row = eps[int(episode_index)]
    return int(row["dataset_from_index"]), int(row["dataset_to_index"])


def _as_uint8_hwc(image: Any) -> np.ndarray:
    """A frame as HxWx3 uint8, whatever LeRobot returned (CHW float in [0, 1] tensors or HWC arrays)."""
    arr = np.asarray(image.numpy() if hasattr(image, "numpy") else image)
    if arr.ndim == 3 and arr.shape[0] == 3 and arr.shape[-1] != 3:
        arr = arr.transpose(1, 2, 0)
    if arr.dtype != np.uint8:
        arr = np.clip(np.round(arr.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    return arr


def read_episode(ds: LeRobotDataset, episode_index: int) -> Episode:
    """Every user column of one episode (image columns stored as video are decoded frame by frame)."""
    start, stop = episode_bounds(ds, episode_index)
    features = feature_dict(ds)
    video_keys = [k for k, ft in features.items() if ft["dtype"] == "video"]
    cols = [k for k in features if k not in video_keys]
    table = ds.hf_dataset.with_format("numpy", columns=cols)[start:stop]
    frames: dict[str, np.ndarray] = {}
    for key in cols:
        value = table[key]
        if features[key]["dtype"] == "image":
            value = np.stack([_as_uint8_hwc(v) for v in value])
        elif features[key]["dtype"] == "string":
            value = np.asarray(
                [str(v[0] if isinstance(v, np.ndarray | list) else v) for v in value], dtype=object
            )
        else:
            value = np.asarray(value).reshape((stop - start, *features[key]["shape"]))
        frames[key] = value
    for key in video_keys:
        frames[key] = np.stack([_as_uint8_hwc(ds[i][key]) for i in range(start, stop)])
    tasks = ds.meta.episodes[int(episode_index)]["tasks"]
    return Episode(index=int(episode_index), task=str(tasks[0]), frames=frames)


def iter_episodes(ds: LeRobotDataset, indices: list[int] | None = None):
    for ep in range(ds.meta.total_episodes) if indices is None else indices:
        yield read_episode(ds, ep)


def transitions(episode: Episode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s_t, a_t, s_{t+1}) of an episode's T real transitions (the terminal frame's hold action is excluded)."""
    imgs = episode.images
    return imgs[:-1], episode.actions[:-1], imgs[1:]


class EpisodeWriter:
    """Append :class:`Episode` objects to a new LeRobot dataset that has exactly the given features."""

    def __init__(
        self,
        repo_id: str,
        root: str | Path,
        features: dict[str, dict[str, Any]],
        fps: int,
        robot_type: str | None = None,
    ) -> None:
        use_videos = any(ft["dtype"] == "video" for ft in features.values())
        self.features = features
        self.dataset = LeRobotDataset.create(
            repo_id, fps=fps, features=features, root=root, robot_type=robot_type, use_videos=use_videos
        )

    def write(self, episode: Episode) -> None:
        missing = [k for k in self.features if k not in episode.frames]
        if missing:
            raise ValueError(f"episode {episode.index} lacks the columns {missing} of the output schema")
        n = episode.length
        for key in self.features:
            if len(episode.frames[key]) != n:
                raise ValueError(f"column {key!r} has {len(episode.frames[key])} rows, expected {n}")
        for i in range(n):
            frame: dict[str, Any] = {"task": episode.task}
            for key, ft in self.features.items():
                value = episode.frames[key][i]
                if ft["dtype"] == "string":
                    frame[key] = str(value)
                elif ft["dtype"] in ("image", "video"):
                    frame[key] = np.ascontiguousarray(value, dtype=np.uint8)
                else:
                    frame[key] = np.asarray(value, dtype=ft["dtype"]).reshape(ft["shape"])
            self.dataset.add_frame(frame)
        self.dataset.save_episode()

    def finalize(self) -> LeRobotDataset:
        self.dataset.finalize()
        return self.dataset


def check_episode(episode: Episode) -> None:
    """Reject an episode that cannot be augmented, with a message naming the problem."""
    for key in (OBS_IMAGE, OBS_STATE, ACTION, OBS_GOAL, REWARD, DONE):
        if key not in episode.frames:
            raise ValueError(f"episode {episode.index} has no {key!r} column; is this a dough dataset?")
    if episode.length < 2:
        raise ValueError(
            f"episode {episode.index} has {episode.length} frame(s); it needs a transition and a terminal frame"
        )
    imgs = episode.images
    if imgs.ndim != 4 or imgs.shape[-1] != 3 or imgs.dtype != np.uint8:
        raise ValueError(
            f"episode {episode.index}: images must be (n, H, W, 3) uint8, got {imgs.shape} {imgs.dtype}"
        )
