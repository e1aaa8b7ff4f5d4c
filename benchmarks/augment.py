"""Generated transitions per second of f_crop and f_model (K = 20), side by side.

    python benchmarks/augment.py                       # CPU, default-width models at 128 px
    python benchmarks/augment.py --device cuda --bf16  # one GPU: batched inference, inference_mode, bf16

The models are untrained (speed does not depend on the weights); episodes are synthetic 128 px trajectories of
``--steps`` transitions. Dataset writing is not included (it is the same for both methods). The last column
extrapolates to the thesis's D_model9 (65250 generated transitions from a 7250-transition source); the target on
one H100 is <= 15 min.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lerobot_dough.augment.crop import random_crop_episode
from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.episodes import Episode
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig
from lerobot_dough.constants import (
    ACTION,
    DONE,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    REWARD,
)

D_MODEL9_TRANSITIONS = 65250


def synthetic_episode(rng: np.random.Generator, steps: int, size: int, index: int) -> Episode:
    n = steps + 1
    img = np.zeros((n, size, size, 3), np.uint8)
    img[..., 2] = 160
    img[:, size // 2 : 3 * size // 4, size // 3 : 2 * size // 3] = (60, 180, 70)
    act = np.column_stack(
        [rng.uniform(0.3, 0.7, n), rng.uniform(0.3, 0.7, n), np.zeros(n), rng.uniform(0, 1, n)]
    )
    frames = {
        OBS_IMAGE: img,
        OBS_STATE: act.astype(np.float32),
        ACTION: act.astype(np.float32),
        OBS_GOAL: np.full((n, GOAL_WIDTH), 0.1, np.float32),
        REWARD: np.zeros((n, 1), np.float32),
        DONE: np.zeros((n, 1), bool),
    }
    return Episode(index=index, task="block", frames=frames)


def bench_crop(episodes: list[Episode]) -> float:
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    n = sum(random_crop_episode(ep, rng)[0].length - 1 for ep in episodes)
    return n / (time.perf_counter() - t)


def bench_model(episodes: list[Episode], args: argparse.Namespace, reproject: str) -> float:
    world = WorldModel(WorldModelConfig(image_size=args.image_size))
    diffusion = ReprojectionModel(DiffusionConfig(image_size=args.image_size))
    cfg = ModelAugConfig(k=args.k, reproject=reproject, batch_size=args.batch_size, bf16=args.bf16)  # type: ignore[arg-type]
    aug = ModelAugmenter(world, diffusion, cfg, device=args.device)
    # warm-up (allocator, oneDNN / cuDNN kernel choice) on a two-transition piece of one episode
    first = episodes[0]
    warm = Episode(index=first.index, task=first.task, frames={k: v[:3] for k, v in first.frames.items()})
    list(aug.augment([warm] * min(args.batch_size, len(episodes)), np.random.default_rng(0)))
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
    t = time.perf_counter()
    n = sum(ep.length - 1 for ep in aug.augment(episodes, np.random.default_rng(1)))
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
    return n / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--bf16", action="store_true")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--image-size", type=int, default=POLICY_IMAGE_SIZE)
    p.add_argument("--k", type=int, default=20)
    args = p.parse_args()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    episodes = [synthetic_episode(rng, args.steps, POLICY_IMAGE_SIZE, i) for i in range(args.episodes)]
    rows = [("f_crop", bench_crop(episodes))]
    for mode in ("none", "all", "outside_dough"):
        label = "f_model U_theta only" if mode == "none" else f"f_model K={args.k} ({mode})"
        rows.append((label, bench_model(episodes, args, mode)))
    base = rows[0][1]
    print(f"device={args.device} bf16={args.bf16} model image {args.image_size}px batch={args.batch_size}")
    print(f"| method | transitions/s | ratio vs f_crop | D_model9 ({D_MODEL9_TRANSITIONS}) time |")
    print("| --- | --- | --- | --- |")
    for label, rate in rows:
        minutes = D_MODEL9_TRANSITIONS / rate / 60
        print(f"| {label} | {rate:.2f} | {rate / base:.4f} | {minutes:.1f} min |")


if __name__ == "__main__":
    main()
