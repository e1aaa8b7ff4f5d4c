"""``lerobot-dough import-arrays``: a LeRobot dataset from offline-RL arrays, one episode at a time.

Offline RL data often comes as flat arrays (the D4RL / d3rlpy layout): ``observations`` (N, D), ``actions``
(N, A), ``rewards`` (N,), and the episode ends as ``terminals`` (a true end: nothing to bootstrap) and
``timeouts`` (a time limit: the episode is cut, not over); or an ``episode_index`` (N,) column instead.
Each episode goes to ``save_episode`` as whole arrays (not frame by frame through ``add_frame``), which writes
the same LeRobotDataset v3: the same files, statistics and metadata. Most of either route's time is LeRobot's
image-embedding pass over every row of every episode, which a dataset without images does not need; the import
skips it (``benchmarks/import_arrays.py`` times both routes).

Columns: ``observation.state``, ``action``, ``next.reward``, ``next.done`` (the episode ends on this row, by a
terminal or a time limit, as LeRobot's own recorder writes it) and ``next.truncated`` (it ends by a time limit),
the ones ``lerobot-dough train`` and ``lerobot-train --policy.type=iql`` read. An episode's last row that is not
flagged a terminal counts as a time limit: a timeout, the end of the arrays, or an ``episode_index`` change
without a terminal. Such a row has no next observation in this layout, so the trainers drop it, as d3rlpy does.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_dough.constants import ACTION, DONE, OBS_STATE, REWARD, TRUNCATED
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)


@dataclass
class ImportArraysConfig:
    #: .npz file with the arrays: observations (N, D), actions (N, A), rewards (N,) and the episode ends as
    #: terminals (N,) and/or timeouts (N,), or episode_index (N,) (see the module help).
    npz: str = ""
    #: Repo id of the new dataset (user/name), as LeRobot names datasets.
    repo_id: str = "local/arrays"
    #: Folder of the new dataset; it must not exist yet (an existing dataset is never overwritten).
    root: str = ""
    #: Frames per second of the data (LeRobot's timestamps; it does not change the training).
    fps: int = 20
    #: The task string of every frame (LeRobot's language instruction column).
    task: str = "offline"
    #: Names of the observation dimensions (default: s0, s1, ...).
    state_names: list[str] | None = None
    #: Names of the action dimensions (default: a0, a1, ...).
    action_names: list[str] | None = None


def _as_2d(name: str, value: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] != n:
        raise DoughUserError(
            f"{name} must have shape (N, dim) with N = {n} frames, got {np.asarray(value).shape}"
        )
    if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)):
        raise DoughUserError(f"{name} must hold finite numbers")
    return arr.astype(np.float32)


def _flags(name: str, value: np.ndarray | None, n: int) -> np.ndarray:
    if value is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(value).reshape(-1)
    if arr.shape[0] != n:
        raise DoughUserError(f"{name} must have N = {n} entries, got {arr.shape[0]}")
    return arr.astype(bool)


def episode_bounds(
    n: int,
    terminals: np.ndarray | None = None,
    timeouts: np.ndarray | None = None,
    episode_index: np.ndarray | None = None,
) -> list[tuple[int, int]]:
    """[start, end) of every episode: from ``episode_index`` (consecutive runs of one value), else an episode
    ends at each terminal or timeout, and at the last frame."""
    if episode_index is not None:
        idx = np.asarray(episode_index).reshape(-1)
        if idx.shape[0] != n:
            raise DoughUserError(f"episode_index must have N = {n} entries, got {idx.shape[0]}")
        ends = np.flatnonzero(np.diff(idx) != 0) + 1
        if len(np.unique(idx)) != len(ends) + 1:
            raise DoughUserError("episode_index must keep each episode's frames together (one run per value)")
    else:
        cut = _flags("terminals", terminals, n) | _flags("timeouts", timeouts, n)
        ends = np.flatnonzero(cut[:-1]) + 1
    edges = [0, *ends.tolist(), n]
    return list(itertools.pairwise(edges))


@contextlib.contextmanager
def _without_image_embedding() -> Iterator[None]:
    """LeRobot's episode writer without its ``embed_images`` pass (for datasets that hold no image).

    ``save_episode`` sends every episode through ``embed_images``: a row-by-row ``datasets.map`` that embeds image
    bytes. With no image column it changes nothing and takes about 80 % of an import (10k frames: 15 of 18.5 s).
    A LeRobot without that hook keeps its writer as it is.
    """
    from lerobot.datasets import dataset_writer

    original = getattr(dataset_writer, "embed_images", None)
    if original is None:
        yield
        return
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def dataset_from_arrays(
    repo_id: str,
    root: str | Path,
    observations: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminals: np.ndarray | None = None,
    timeouts: np.ndarray | None = None,
    episode_index: np.ndarray | None = None,
    fps: int = 20,
    task: str = "offline",
    state_names: list[str] | None = None,
    action_names: list[str] | None = None,
    progress: bool = True,
):
    """Write the arrays as a new LeRobotDataset v3 at ``root`` and return it (opened for reading)."""
    from lerobot.datasets import LeRobotDataset
    from tqdm import tqdm

    root = Path(root)
    if root.exists():
        raise DoughUserError(
            f"{root} already exists: choose a new --root (an existing dataset is never overwritten)"
        )
    n = int(np.asarray(rewards).reshape(-1).shape[0])
    if n == 0:
        raise DoughUserError("the arrays hold no frame")
    obs = _as_2d("observations", observations, n)
    act = _as_2d("actions", actions, n)
    rew = _as_2d("rewards", np.asarray(rewards).reshape(-1), n)
    terminal = _flags("terminals", terminals, n)
    _flags("timeouts", timeouts, n)  # checked; an episode's end is a time limit unless it is a terminal
    bounds = episode_bounds(n, terminals, timeouts, episode_index)
    done = np.zeros(n, dtype=bool)
    done[[b - 1 for _, b in bounds]] = True
    truncated = done & ~terminal
    # A terminal flag inside an episode (episode_index given) ends nothing there: keep it as it was given.
    done |= terminal
    for label, names, dim in (
        ("state_names", state_names, obs.shape[1]),
        ("action_names", action_names, act.shape[1]),
    ):
        if names is not None and len(names) != dim:
            raise DoughUserError(f"--{label} names {len(names)} dimensions, the arrays have {dim}")
    features = {
        OBS_STATE: {
            "dtype": "float32",
            "shape": (obs.shape[1],),
            "names": state_names or [f"s{i}" for i in range(obs.shape[1])],
        },
        ACTION: {
            "dtype": "float32",
            "shape": (act.shape[1],),
            "names": action_names or [f"a{i}" for i in range(act.shape[1])],
        },
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        TRUNCATED: {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id, fps=fps, root=root, features=features, use_videos=False)
    with _without_image_embedding():
        try:
            for episode, (a, b) in enumerate(
                tqdm(bounds, desc="import", unit="episode", disable=not progress)
            ):
                size = b - a
                ds.save_episode(
                    episode_data={
                        "size": size,
                        "task": [task] * size,
                        "episode_index": episode,
                        "frame_index": np.arange(size),
                        "timestamp": (np.arange(size) / fps).astype(np.float32),
                        "index": None,  # both numbered by save_episode
                        "task_index": None,
                        OBS_STATE: obs[a:b],
                        ACTION: act[a:b],
                        REWARD: rew[a:b],
                        DONE: done[a:b, None],
                        TRUNCATED: truncated[a:b, None],
                    }
                )
        finally:
            ds.finalize()
    logger.info(
        "Imported %d frames in %d episodes into %s (%d end by a time limit, %d by a terminal)",
        n,
        len(bounds),
        root,
        int(truncated.sum()),
        len(bounds) - int(truncated.sum()),
    )
    return LeRobotDataset(repo_id, root=root)


def import_arrays(cfg: ImportArraysConfig) -> None:
    if not cfg.npz or not cfg.root:
        raise DoughUserError("import-arrays needs --npz=<file.npz> and --root=<new dataset folder>")
    path = Path(cfg.npz)
    if not path.is_file():
        raise DoughUserError(f"--npz={path}: no such file")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    missing = [k for k in ("observations", "actions", "rewards") if k not in arrays]
    if missing:
        raise DoughUserError(f"--npz={path} lacks {missing} (it holds {sorted(arrays)})")
    ds = dataset_from_arrays(
        cfg.repo_id,
        cfg.root,
        arrays["observations"],
        arrays["actions"],
        arrays["rewards"],
        terminals=arrays.get("terminals"),
        timeouts=arrays.get("timeouts"),
        episode_index=arrays.get("episode_index"),
        fps=cfg.fps,
        task=cfg.task,
        state_names=cfg.state_names,
        action_names=cfg.action_names,
    )
    print(f"{cfg.root}: {ds.meta.total_frames} frames, {ds.meta.total_episodes} episodes ({cfg.repo_id})")
