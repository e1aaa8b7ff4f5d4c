"""IQL gradient steps per second on dough images: cached frozen-encoder features vs end-to-end image training.

Both sides train the same policy (goal-conditioned encoder, actor, twin Q, V) on the same synthetic dough-schema
dataset at batch 64, in one process and one torch thread, side by side:

* ``images``: the fast trainer on the image buffer, the encoders trained (what ``lerobot-train`` does per step);
* ``images (frozen)``: the same with the pre-trained encoder frozen, still encoding images every step;
* ``features``: the fast trainer on cached features of the frozen encoder (``--cache_features``), eager and
  compiled.

    .venv/bin/python benchmarks/iql_features.py [--steps 400] [--image-steps 20] [--downsample 1 2]
        [--feature-dim 16] [--relief]

``--feature-dim 64 --relief`` is the CPU presets' policy (64 encoder features, the dough relief input).

The rates are the trainer's own ``steps_per_s`` over its log windows after the first (which holds the warm-up
and, compiled, the compilation).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "policies"))

from iql_data import dough_like_dataset  # noqa: E402

from lerobot_dough.policies.iql import IQLConfig  # noqa: E402
from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder  # noqa: E402
from lerobot_dough.training.data import FastDatasetConfig  # noqa: E402
from lerobot_dough.training.fast_train import FastTrainConfig, train  # noqa: E402

REPO = "bench/dough_like"


def _encoder(path: Path, downsample: int, feature_dim: int) -> Path:
    from safetensors.torch import save_file

    enc = GoalConditionedEncoder((3, 128, 128), goal_dim=128, feature_dim=feature_dim, downsample=downsample)
    save_file({k: v.contiguous() for k, v in enc.state_dict().items()}, str(path))
    return path


def _run(root: Path, out: Path, steps: int, **kwargs) -> tuple[float, float]:
    """-> (median steps/s over the log windows after the first, wall seconds of the whole run)."""
    policy = kwargs.pop("policy")
    window = max(steps // 5, 1)
    cfg = FastTrainConfig(
        dataset=FastDatasetConfig(repo_id=REPO, root=str(root)),
        policy=policy,
        output_dir=str(out),
        steps=window * 5,
        batch_size=64,
        log_freq=window,
        eval_freq=0,
        **kwargs,
    )
    t0 = time.perf_counter()
    train(cfg)
    wall = time.perf_counter() - t0
    with open(out / "train_metrics.csv") as f:
        rates = [float(r["steps_per_s"]) for r in csv.DictReader(f)][1:]
    return statistics.median(rates), wall


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=400, help="steps of each feature run")
    parser.add_argument(
        "--image-steps", type=int, default=20, help="steps of each image run (about 1 s each)"
    )
    parser.add_argument("--downsample", type=int, nargs="+", default=[1, 2], help="encoder_downsample values")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-compile", action="store_true", help="skip the compiled feature run")
    parser.add_argument("--feature-dim", type=int, default=16, help="encoder features (the CPU presets: 64)")
    parser.add_argument(
        "--relief", action="store_true", help="the dough relief input (the CPU presets' policy)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        root = tmp / "ds"
        dough_like_dataset(root, episodes=20, steps=10, repo_id=REPO)  # 220 frames
        rows = []
        for ds in args.downsample:
            enc = _encoder(tmp / f"enc{ds}.safetensors", ds, args.feature_dim)

            def policy(frozen: bool, ds: int = ds, enc: Path = enc) -> IQLConfig:
                return IQLConfig(
                    device="cpu",
                    encoder_downsample=ds,
                    pretrained_encoder_path=str(enc),
                    freeze_encoder=frozen,
                    encoder_feature_dim=args.feature_dim,
                    relief_input=args.relief,
                )

            img, _ = _run(
                root, tmp / f"img{ds}", args.image_steps, policy=policy(False), cache_features=False
            )
            frozen, _ = _run(
                root, tmp / f"imgf{ds}", args.image_steps, policy=policy(True), cache_features=False
            )
            feat, _ = _run(root, tmp / f"feat{ds}", args.steps, policy=policy(True), feature_views=4)
            rows.append((f"{128 // ds} px", "images, encoders trained", img, img))
            rows.append((f"{128 // ds} px", "images, encoder frozen", frozen, img))
            rows.append((f"{128 // ds} px", "cached features, eager", feat, img))
            if not args.no_compile:
                comp, _ = _run(root, tmp / f"featc{ds}", args.steps * 5, policy=policy(True), compile=True)
                rows.append((f"{128 // ds} px", "cached features, compiled", comp, img))
        heads = f"{args.feature_dim} features" + (" + relief" if args.relief else "")
        print(
            f"\nIQL steps/s at batch 64, {args.threads} thread(s), {heads}; ratio vs end-to-end image training"
        )
        print("| encoder input | route | steps/s | ratio vs images |")
        print("| --- | --- | --- | --- |")
        for size, route, rate, base in rows:
            print(f"| {size} | {route} | {rate:.2f} | {rate / base:.1f}x |")


if __name__ == "__main__":
    main()
