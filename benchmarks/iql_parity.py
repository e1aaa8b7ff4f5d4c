"""Quality parity: Pendulum-v1 return of our IQL vs d3rlpy's IQL after the same number of gradient steps.

Same mixed-quality offline data (benchmarks/pendulum_data.py), sizes and hyper-parameters (expectile 0.9,
beta 5, batch 64, [256, 256] MLPs, target rate 0.005; LayerNorm in Q and V on both sides, our default, or on
neither with ``--critic-layer-norm off``). Both policies act deterministically on the same evaluation seeds.

    bash benchmarks/setup_d3rlpy.sh
    .venv/bin/python benchmarks/iql_parity.py --steps 20000 [--device cuda]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from iql import d3rlpy_iql  # noqa: E402
from pendulum_data import REPO_ID, evaluate_checkpoint, write_datasets  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes per policy")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--critic-layer-norm", choices=["on", "off"], default="on", help="for both policies")
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    import torch

    from lerobot_dough.policies.iql import IQLConfig
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig, train

    torch.set_num_threads(a.threads)
    env = {**os.environ, "OMP_NUM_THREADS": str(a.threads), "HF_HUB_OFFLINE": "1"}
    work = a.workdir or Path(tempfile.mkdtemp(prefix="iql_parity_"))
    ds_root, npz = write_datasets(work / "data")
    ln = a.critic_layer_norm == "on"
    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id=REPO_ID, root=str(ds_root)),
            policy=IQLConfig(device=a.device, expectile=0.9, beta=5.0, critic_layer_norm=ln),
            output_dir=str(work / f"ours_{time.time_ns()}"),
            steps=a.steps,
            batch_size=64,
            log_freq=max(a.steps // 10, 1),
            eval_freq=0,
            test_fraction=0.0,
        )
    )
    ours = evaluate_checkpoint(ckpt / "pretrained_model", a.episodes)
    theirs = d3rlpy_iql(npz, a.steps, a.device, 64, env, eval_episodes=a.episodes, layer_norm=ln)["return"]
    print(
        f"\nPendulum-v1 return after {a.steps} IQL steps ({a.episodes} episodes, higher is better; "
        f"critic LayerNorm {a.critic_layer_norm})"
    )
    print(f"{'policy':<12} {'return':>10}")
    print(f"{'ours':<12} {ours:>10.1f}")
    print(f"{'d3rlpy':<12} {theirs:>10.1f}")
    print(f"parity (ours >= d3rlpy): {ours >= theirs}")


if __name__ == "__main__":
    main()
