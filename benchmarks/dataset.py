"""Dough dataset storage: PNG images in parquet vs. MP4 video, at the policy size and at the display size.

Measures, for each storage: recording rate through DoughRecorder (transitions/s, including the per-episode
crash-safe commit), bytes per transition on disk, and training-time loading throughput (frames/s through a torch
DataLoader with delta timestamps [0, 1 frame] on the image, as IQL loads it). At the display size (480x640) the
same is measured with a plain LeRobot dataset (the dough schema's policy image is square).

Then the merge of two recorder-written datasets (one file per episode, as ``collect`` merges its worker shards),
with LeRobot's packing (each source file appended to a growing destination file, re-written every time) against
one file per episode (``concatenate=False``, what ``collect`` uses), and that unpacked merge through LeRobot's
own ``aggregate_datasets`` (every data file round-tripped through ``datasets``, episode metadata appended file by
file) against ours (one metadata file per source, data re-indexed with pyarrow).

    python benchmarks/dataset.py --episodes 6 --steps 20 [--merge-episodes 15]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import DATASET_FPS, DISPLAY_IMAGE_HW, OBS_IMAGE, POLICY_IMAGE_SIZE, REWARD
from lerobot_dough.dataset.aggregate import aggregate_dough_datasets
from lerobot_dough.dataset.recorder import DoughRecorder


def frames(rng: np.random.Generator, hw: tuple[int, int], n: int) -> list[np.ndarray]:
    """A moving green blob on a noisy blue background: roughly camera-like compressibility."""
    h, w = hw
    out = []
    base = np.zeros((h, w, 3), np.uint8)
    base[..., 2] = 150
    for t in range(n):
        img = base.copy()
        x0 = int((0.2 + 0.4 * t / max(n, 1)) * w)
        img[int(0.55 * h) : int(0.75 * h), x0 : x0 + w // 4] = (40, 200, 60)
        img = np.clip(img.astype(np.int16) + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
        out.append(img)
    return out


def dir_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def record_dough(
    root: Path, use_videos: bool, episodes: int, steps: int, repo_id: str = "bench/dough"
) -> tuple[float, int]:
    rng = np.random.default_rng(0)
    state = np.array([0.5, 0.5, 0.0, 1.0], np.float32)
    goal = np.full(128, 0.1, np.float32)
    imgs = frames(rng, (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE), steps + 1)
    start = time.perf_counter()
    with DoughRecorder.create(repo_id, root, use_videos=use_videos) as rec:
        for _ in range(episodes):
            rec.start_episode("block", goal, "scripted", initial_iou=0.1)
            for t in range(steps):
                rec.add_transition(imgs[t], state, state, reward=0.2)
            rec.end_episode(imgs[steps], state, 0.2)
    return time.perf_counter() - start, episodes * steps


def record_plain(
    root: Path, hw: tuple[int, int], use_videos: bool, episodes: int, steps: int
) -> tuple[float, int]:
    rng = np.random.default_rng(0)
    features = {
        OBS_IMAGE: {
            "dtype": "video" if use_videos else "image",
            "shape": (*hw, 3),
            "names": ["height", "width", "channels"],
        },
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
    }
    imgs = frames(rng, hw, steps)
    start = time.perf_counter()
    ds = LeRobotDataset.create(
        "bench/plain", fps=DATASET_FPS, features=features, root=root, use_videos=use_videos
    )
    for _ in range(episodes):
        for t in range(steps):
            ds.add_frame({OBS_IMAGE: imgs[t], REWARD: np.array([0.2], np.float32), "task": "block"})
        ds.save_episode()
    ds.finalize()
    return time.perf_counter() - start, episodes * steps


def load_rate(repo_id: str, root: Path, batches: int, batch_size: int = 32) -> float:
    ds = LeRobotDataset(
        repo_id, root=root, delta_timestamps={OBS_IMAGE: [0.0, 1 / DATASET_FPS]}, video_backend="pyav"
    )
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=0)
    n, start = 0, time.perf_counter()
    for i, batch in enumerate(loader):
        n += batch[OBS_IMAGE].shape[0]
        if i + 1 >= batches:
            break
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument(
        "--merge-episodes", type=int, default=15, help="episodes per merged dataset (0: skip)"
    )
    args = parser.parse_args()
    rows = []
    tmp = Path(tempfile.mkdtemp())
    try:
        for label, hw in (("128x128 (dough)", None), ("480x640 (display)", DISPLAY_IMAGE_HW)):
            for use_videos in (False, True):
                root = tmp / f"{hw}-{use_videos}"
                if hw is None:
                    secs, n = record_dough(root, use_videos, args.episodes, args.steps)
                    repo = "bench/dough"
                else:
                    secs, n = record_plain(root, hw, use_videos, args.episodes, args.steps)
                    repo = "bench/plain"
                rate = load_rate(repo, root, args.batches)
                rows.append((label, "video" if use_videos else "image", n / secs, dir_bytes(root) / n, rate))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(
        f"{'size':<18} {'storage':<7} {'record tr/s':>12} {'bytes/tr':>10} {'load fr/s':>10}  ratios image/video"
    )
    for i, (label, storage, rec, size, load) in enumerate(rows):
        ratio = ""
        if storage == "video":
            img = rows[i - 1]
            ratio = f"record x{img[2] / rec:.2f}, size x{img[3] / size:.2f}, load x{img[4] / load:.2f}"
        print(f"{label:<18} {storage:<7} {rec:>12.1f} {size:>10.0f} {load:>10.1f}  {ratio}")
    if args.merge_episodes > 0:
        merge_table(args.merge_episodes, args.steps)


def merge_table(episodes: int, steps: int) -> None:
    """Seconds to merge two recorder datasets, packed (LeRobot's default) vs one file per episode."""
    tmp = Path(tempfile.mkdtemp())
    try:
        roots = [tmp / "a", tmp / "b"]
        for k, root in enumerate(roots):
            record_dough(root, False, episodes, steps, repo_id=f"bench/shard{k}")
        import lerobot.datasets.aggregate as lerobot_aggregate

        ids = ["bench/shard0", "bench/shard1"]
        runs = {
            "packed": lambda out: aggregate_dough_datasets(ids, "bench/merged", roots, out, True),
            "stock": lambda out: lerobot_aggregate.aggregate_datasets(
                ids,
                "bench/merged",
                roots=roots,
                aggr_root=out,
                concatenate_data=False,
                concatenate_videos=False,
            ),
            "ours": lambda out: aggregate_dough_datasets(ids, "bench/merged", roots, out, False),
        }
        secs = {}
        for name, run in runs.items():
            start = time.perf_counter()
            out = tmp / f"merged-{name}"
            run(out)
            secs[name] = time.perf_counter() - start
            assert LeRobotDataset("bench/merged", root=out).meta.total_episodes == 2 * episodes
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nmerge of 2 x {episodes} one-episode files ({steps} transitions each, 128x128 images)")
    print(f"{'mode':<44} {'seconds':>8}  vs packed")
    labels = {
        "packed": "packed (LeRobot default)",
        "stock": "one file per episode, LeRobot's aggregate",
        "ours": "one file per episode, ours (collect)",
    }
    for name, label in labels.items():
        print(f"{label:<44} {secs[name]:>8.1f}  x{secs['packed'] / secs[name]:.2f}")


if __name__ == "__main__":
    main()
