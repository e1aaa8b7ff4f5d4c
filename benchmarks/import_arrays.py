"""Bringing your own data: a state-only dataset from arrays, and the fast trainer's start on it.

Rows, on the same arrays (``--frames`` frames in episodes of ``--episode-length``, 3-d states, 1-d actions):

- ``add_frame``: LeRobot's per-frame API (``LeRobotDataset.add_frame`` + ``save_episode``), the baseline;
- ``import-arrays``: ``lerobot_dough.dataset.arrays.dataset_from_arrays`` (whole episodes to ``save_episode``);
- ``buffer, decoded``: the fast trainer's replay buffer built from the dataset (what every training start paid);
- ``buffer, cached``: the same buffer read back from ``--cache_dir`` (every later start).

    python benchmarks/import_arrays.py [--frames 100000] [--episode-length 200]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import ACTION, DONE, OBS_STATE, REWARD
from lerobot_dough.dataset.arrays import dataset_from_arrays


def arrays(frames: int, length: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    timeouts = (np.arange(frames) % length) == length - 1
    return {
        "observations": rng.normal(size=(frames, 3)).astype(np.float32),
        "actions": rng.uniform(-2, 2, size=(frames, 1)).astype(np.float32),
        "rewards": rng.normal(size=frames).astype(np.float32),
        "terminals": np.zeros(frames, bool),
        "timeouts": timeouts,
    }


def with_add_frame(a: dict[str, np.ndarray], root: Path) -> None:
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (3,), "names": ["s0", "s1", "s2"]},
        ACTION: {"dtype": "float32", "shape": (1,), "names": ["a0"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("bench/add_frame", fps=20, root=root, features=features, use_videos=False)
    ends = np.flatnonzero(a["timeouts"] | a["terminals"]).tolist()
    start = 0
    for end in ends:
        for t in range(start, end + 1):
            ds.add_frame(
                {
                    OBS_STATE: a["observations"][t],
                    ACTION: a["actions"][t],
                    REWARD: a["rewards"][t : t + 1],
                    DONE: a["terminals"][t : t + 1],
                    "task": "offline",
                }
            )
        ds.save_episode()
        start = end + 1
    ds.finalize()


def buffer_seconds(root: Path, cache: Path, out: Path) -> float:
    """Seconds to the first gradient step of ``lerobot-dough train`` (1 step), which builds the buffer."""
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig, train

    cfg = FastTrainConfig(
        dataset=FastDatasetConfig(repo_id="bench/import", root=str(root)),
        output_dir=str(out),
        steps=1,
        eval_freq=0,
        cache_dir=str(cache),
    )
    cfg.policy.device = "cpu"
    cfg.policy.push_to_hub = False
    t0 = time.perf_counter()
    train(cfg)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--episode-length", type=int, default=200)
    args = parser.parse_args()
    torch.set_num_threads(1)
    a = arrays(args.frames, args.episode_length)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        with_add_frame(a, tmp / "add_frame")
        rows.append(("add_frame (baseline)", time.perf_counter() - t0))
        t0 = time.perf_counter()
        dataset_from_arrays("bench/import", tmp / "import", **a, progress=False)
        rows.append(("import-arrays", time.perf_counter() - t0))
        rows.append(
            ("buffer, decoded (train start)", buffer_seconds(tmp / "import", tmp / "cache", tmp / "r1"))
        )
        rows.append(
            ("buffer, cached (train start)", buffer_seconds(tmp / "import", tmp / "cache", tmp / "r2"))
        )
    load = os.getloadavg()[0]
    print(f"\n{args.frames} frames, episodes of {args.episode_length}, load average {load:.2f}\n")
    print("| step | seconds | x baseline |")
    print("|---|---|---|")
    for i, (name, sec) in enumerate(rows):
        base = rows[0][1] if i < 2 else rows[2][1]
        print(f"| {name} | {sec:.1f} | {sec / base:.3f} |")
    print("\nratios: the imports against add_frame, the cached start against the decoded one")


if __name__ == "__main__":
    main()
