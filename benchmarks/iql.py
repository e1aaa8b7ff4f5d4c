"""IQL gradient steps per second: our fast trainer vs lerobot-train (--policy.type=iql) vs d3rlpy's IQL.

Same data (mixed-quality Pendulum-v1, benchmarks/pendulum_data.py), same networks ([256, 256] MLPs for actor,
twin Q and V; LayerNorm in Q and V on both sides, our policy's default ``critic_layer_norm``, or on neither with
``--critic-layer-norm off``), batch 64, expectile 0.9, beta 5. Run side by side in one invocation:

    bash benchmarks/setup_d3rlpy.sh            # once: d3rlpy in .venv-bench
    .venv/bin/python benchmarks/iql.py --steps 2000 [--compile] [--lerobot-train-steps 200] [--device cuda]

Our fast path's rate is measured inside its loop (fast_train's ``steps_per_s`` per log window, after a
warm-up window); d3rlpy's inside its ``fit`` over windows of the same length (a step callback), once before
and once after ours; lerobot-train's as (T(2N) - T(N)) / N over two subprocess runs, so start-up cancels out.
The table gives each trainer's median window rate (a shared machine's slow spells hit single windows; the
median of d3rlpy's windows pools both of its runs) and, in brackets, the plain rate over all timed steps.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from pendulum_data import REPO_ID, write_datasets  # noqa: E402


def fast_path(
    ds_root: Path, out: Path, steps: int, device: str, batch: int, compile_: bool, layer_norm: bool
) -> tuple[float, float]:
    """-> (median window rate, rate over all timed steps)."""
    from lerobot_dough.policies.iql import IQLConfig
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig, train

    warm = max(steps // 10, 50)
    windows = -(-steps // warm)  # timed log windows after the warm-up window
    cfg = FastTrainConfig(
        dataset=FastDatasetConfig(repo_id=REPO_ID, root=str(ds_root)),
        policy=IQLConfig(device=device, expectile=0.9, beta=5.0, critic_layer_norm=layer_norm),
        output_dir=str(out),
        steps=warm * (windows + 1),
        batch_size=batch,
        log_freq=warm,
        eval_freq=0,
        test_fraction=0.0,
        compile=compile_,
    )
    train(cfg)
    with open(out / "train_metrics.csv") as f:
        rates = [float(r["steps_per_s"]) for r in csv.DictReader(f)][1:]  # the first window includes warm-up
    return statistics.median(rates), len(rates) * warm / sum(warm / r for r in rates)


def lerobot_train(
    ds_root: Path, out: Path, steps: int, device: str, batch: int, env: dict, layer_norm: bool
) -> float:
    def run(n: int) -> float:
        args = [
            str(REPO / ".venv/bin/lerobot-train"),
            "--policy.type=iql",
            f"--dataset.repo_id={REPO_ID}",
            f"--dataset.root={ds_root}",
            f"--policy.device={device}",
            "--policy.push_to_hub=false",
            "--policy.expectile=0.9",
            "--policy.beta=5.0",
            f"--policy.critic_layer_norm={str(layer_norm).lower()}",
            f"--batch_size={batch}",
            f"--steps={n}",
            f"--save_freq={n}",
            f"--log_freq={max(n // 4, 1)}",
            "--num_workers=2",
            "--wandb.enable=false",
            f"--output_dir={out / str(n)}",
        ]
        t0 = time.perf_counter()
        subprocess.run(args, check=True, env=env, capture_output=True)
        return time.perf_counter() - t0

    return steps / (run(2 * steps) - run(steps))


def d3rlpy_iql(
    npz: Path,
    steps: int,
    device: str,
    batch: int,
    env: dict,
    eval_episodes: int = 0,
    layer_norm: bool = False,
) -> dict:
    python = REPO / ".venv-bench/bin/python"
    if not python.exists():
        raise SystemExit("d3rlpy venv missing: run `bash benchmarks/setup_d3rlpy.sh` first.")
    args = [str(python), str(HERE / "d3rlpy_iql_runner.py"), f"--data={npz}", f"--steps={steps}"]
    args += [f"--batch={batch}", f"--device={device}", f"--eval-episodes={eval_episodes}"]
    args += [f"--window={max(steps // 10, 50)}"]  # the fast path's log window
    args += ["--critic-layer-norm"] if layer_norm else []
    proc = subprocess.run(args, check=True, env=env, capture_output=True, text=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads for every contender")
    p.add_argument(
        "--compile",
        action="store_true",
        help="also time the fast path with --compile=true (compiles ~1.5 min)",
    )
    p.add_argument(
        "--critic-layer-norm",
        choices=["on", "off"],
        default="on",
        help="LayerNorm after the hidden layers of Q and V, for every contender (on: our policy's default)",
    )
    p.add_argument("--skip-lerobot-train", action="store_true")
    p.add_argument(
        "--lerobot-train-steps",
        type=int,
        default=None,
        help="timed steps for lerobot-train (default --steps; it is about 30x slower than the others)",
    )
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    env = {**os.environ, "OMP_NUM_THREADS": str(a.threads), "HF_HUB_OFFLINE": "1"}
    work = a.workdir or Path(tempfile.mkdtemp(prefix="iql_bench_"))
    ds_root, npz = write_datasets(work / "data")
    ln = a.critic_layer_norm == "on"
    results: dict[str, tuple[float, float]] = {}  # name -> (median window rate, overall rate)
    d3rlpy_first = d3rlpy_iql(npz, a.steps, a.device, a.batch, env, layer_norm=ln)
    results["ours: fast path (lerobot-dough train)"] = fast_path(
        ds_root, work / f"fast_{time.time_ns()}", a.steps, a.device, a.batch, False, ln
    )
    if a.compile:
        results["ours: fast path, --compile=true"] = fast_path(
            ds_root, work / f"fastc_{time.time_ns()}", a.steps, a.device, a.batch, True, ln
        )
    if not a.skip_lerobot_train:
        steps = a.lerobot_train_steps or a.steps
        rate = lerobot_train(ds_root, work / f"lr_{time.time_ns()}", steps, a.device, a.batch, env, ln)
        results["ours: lerobot-train --policy.type=iql"] = (rate, rate)
    # d3rlpy runs again last: its runs bracket ours in time, so a load change during the run cancels out.
    d3rlpy_last = d3rlpy_iql(npz, a.steps, a.device, a.batch, env, layer_norm=ln)
    windows = d3rlpy_first["window_steps_per_s"] + d3rlpy_last["window_steps_per_s"]
    overall = (d3rlpy_first["steps_per_s"] + d3rlpy_last["steps_per_s"]) / 2
    results = {"d3rlpy IQL": (statistics.median(windows), overall), **results}
    base, base_overall = results["d3rlpy IQL"]
    print(
        f"\nIQL gradient steps/s, Pendulum-v1 mixed data, batch {a.batch}, [256, 256] MLPs, device {a.device}, "
        f"{a.threads} thread(s), {a.steps} timed steps, critic LayerNorm {a.critic_layer_norm}; "
        "median of the log windows (all timed steps)"
    )
    print(f"{'trainer':<42} {'steps/s':>18} {'vs d3rlpy':>18}")
    for name, (median, total) in results.items():
        print(
            f"{name:<42} {median:>8.1f} ({total:>7.1f}) {median / base:>8.2f}x ({total / base_overall:>5.2f}x)"
        )
    print(
        f"(d3rlpy: {d3rlpy_first['steps_per_s']:.1f} steps/s before ours, {d3rlpy_last['steps_per_s']:.1f} after; "
        f"window rates {min(windows):.1f}-{max(windows):.1f})"
    )
    fast = max(v[0] for k, v in results.items() if k.startswith("ours: fast path"))
    print(f"\n1M steps at this rate: fast path {1e6 / fast / 60:.1f} min, d3rlpy {1e6 / base / 60:.1f} min")


if __name__ == "__main__":
    main()
