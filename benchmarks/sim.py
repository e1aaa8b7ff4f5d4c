"""Simulator throughput: transitions per second (one commanded action with its motion and settling, rendered at
128x128), against the target of 7250 transitions in 10 minutes on a 2-core machine (about 12 per second).

Actions follow a scripted-demonstration distribution: the target is near the dough half of the time (pushes,
dents, grips), elsewhere in the workspace otherwise; every 10th transition resets the cell (as episodes do).
Modes: one process, two worker processes (Warp's CPU backend is single-threaded) and the batched cell on CPU;
with ``--cuda`` also the batched cell on CUDA (target 1000 transitions/s on one H100).

``--baseline-module NAME`` runs the same modes with another importable copy of the simulator (same API, e.g. an
older ``lerobot_dough/sim`` copied to a directory on PYTHONPATH with its ``lerobot_dough.sim`` imports renamed)
side by side, and prints the speed-up against it.

    python benchmarks/sim.py [--transitions 60] [--batch 8] [--fidelity default] [--cuda] [--baseline-module M]
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import time

import numpy as np

TARGET_PER_S = 7250 / 600.0
CUDA_TARGET_PER_S = 1000.0
SIM_MODULE = "lerobot_dough.sim"


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    near = rng.random(n) < 0.5
    x = np.where(near, rng.uniform(0.3, 0.7, n), rng.uniform(0.05, 0.95, n))
    y = np.where(near, rng.uniform(0.55, 0.75, n), rng.uniform(0.2, 0.75, n))
    gamma = rng.choice([-1, 0, 1], size=n, p=[0.2, 0.6, 0.2])
    d = rng.choice([0.0, 0.5, 1.0], size=n)
    return np.stack([x, y, gamma, d], axis=1)


def _single(args: tuple[int, int, str, str]) -> tuple[int, float, float]:
    """(transitions, seconds, mean simulated substeps per transition) of one process."""
    n, seed, fidelity, module = args
    sim = importlib.import_module(module)
    cell = sim.DoughCell(sim.CellConfig.preset(fidelity), seed=seed)
    cell.reset()
    cell.step(np.array([0.5, 0.3, 0, 1.0]))  # compile / warm up outside the timing
    acts = _actions(np.random.default_rng(seed), n)
    substeps = 0
    t0 = time.perf_counter()
    for k, a in enumerate(acts):
        if k % 10 == 9:
            cell.reset()
        substeps += cell.step(a).substeps
        cell.render()
    return n, time.perf_counter() - t0, substeps / n


def _batched(n: int, batch: int, fidelity: str, device: str, module: str) -> tuple[int, float, float]:
    sim = importlib.import_module(module)
    cell = sim.BatchedDoughCell(batch, sim.CellConfig.preset(fidelity, device=device), seed=0)
    cell.reset()
    cell.step(np.tile([0.5, 0.3, 0, 1.0], (batch, 1)))
    rng = np.random.default_rng(0)
    steps = max(1, n // batch)
    substeps = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        substeps += sum(r.substeps for r in cell.step(_actions(rng, batch)))
        cell.render()
    return steps * batch, time.perf_counter() - t0, substeps / (steps * batch)


def _modes(args: argparse.Namespace, module: str) -> list[tuple[str, int, float, float, float]]:
    """Rows (mode, transitions, seconds, substeps per transition, target) for one simulator module."""
    rows = []
    n, dt, sub = _single((args.transitions, 0, args.fidelity, module))
    rows.append(("single process", n, dt, sub, TARGET_PER_S))
    with mp.get_context("spawn").Pool(2) as pool:
        results = pool.map(_single, [(args.transitions, s, args.fidelity, module) for s in (1, 2)])
    # per-process timings exclude the warm-up; the total rate sums both processes
    rate2 = sum(k / t for k, t, _ in results)
    total = sum(k for k, _, _ in results)
    rows.append(("2 processes", total, total / rate2, float(np.mean([s for *_, s in results])), TARGET_PER_S))
    n, dt, sub = _batched(args.transitions, args.batch, args.fidelity, "cpu", module)
    rows.append((f"batched CPU ({args.batch} envs)", n, dt, sub, TARGET_PER_S))
    if args.cuda:
        n, dt, sub = _batched(args.transitions * 20, 1024, args.fidelity, "cuda", module)
        rows.append(("batched CUDA (1024 envs)", n, dt, sub, CUDA_TARGET_PER_S))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--transitions", type=int, default=60, help="transitions per process / mode")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--fidelity", default="default", choices=["fast", "default", "high"])
    parser.add_argument("--cuda", action="store_true", help="also run the batched cell on CUDA")
    parser.add_argument("--baseline-module", default=None, help="another simulator copy to compare against")
    args = parser.parse_args()
    rows = _modes(args, SIM_MODULE)
    base = _modes(args, args.baseline_module) if args.baseline_module else None
    print(
        f"\nfidelity={args.fidelity}  target: 7250 transitions in 10 min = {TARGET_PER_S:.1f}/s total (2 cores)"
    )
    head = f"{'mode':<26} {'transitions':>11} {'seconds':>8} {'trans/s':>8} {'substeps/tr':>11} {'vs target':>10}"
    print(head + (f" {'vs baseline':>12}" if base else ""))
    table = [(SIM_MODULE, rows)] + ([(args.baseline_module, base)] if base else [])
    for module, module_rows in table:
        if base:
            print(f"-- {module}")
        for k, (name, n, t, sub, target) in enumerate(module_rows):
            line = f"{name:<26} {n:>11d} {t:>8.2f} {n / t:>8.2f} {sub:>11.0f} {n / t / target:>10.2f}"
            if base:
                b_n, b_t = base[k][1], base[k][2]
                line += f" {(n / t) / (b_n / b_t):>11.2f}x"
            print(line)
    if not args.cuda:
        print(
            "batched CUDA: target 1000 transitions/s on one H100 - unmeasured here (no GPU); run with --cuda"
        )


if __name__ == "__main__":
    main()
