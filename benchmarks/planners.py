"""Cost and reach of the planners on the 8 evaluation tasks (docs/planning.md).

For each planner: its budget (candidates x horizon x iterations), the wall time per decision on this machine
(mean and largest), the last-state IoU improvement over s_0 per task (Table 6.3's metric; mean over attempts),
their sum, the wall time of the whole run, and the time a 3-attempt evaluation of the same tasks would take on
``--workers`` processes at each task's measured time per decision: at the wall time measured here ("3-attempt
est.") and at the CPU time ("idle est.", what it takes on as many otherwise idle cores; the planners run on one
thread). The tasks' reference scripts (``scripted``) are printed alongside.
The load average is printed before and after: the timings are only comparable at similar load.

    python benchmarks/planners.py [--planners oracle,wm_mpc --models-dir DIR] [--attempts 1] [--workers 2]
        [--tasks place_r,cut] [--oracle-budget 24x3x2] [--wm-budget 24x2x2] [--fidelity fast]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

#: Decisions an 8-task x 3-attempt evaluation takes (6 tasks of horizon 10, 2 of horizon 50).
FULL_EVALUATION_ATTEMPTS = 3


def _attempt(job: tuple[str, str, str, int, str]) -> tuple[str, str, list[float], list[float], list[float]]:
    """One attempt: (policy name, task, IoU sequence, wall seconds and CPU seconds per decision)."""
    import torch

    from lerobot_dough.envs.dough_env import DoughEnv
    from lerobot_dough.envs.episode import EnvWorld
    from lerobot_dough.sources.factory import SourceSpec, make_source

    torch.set_num_threads(1)
    name, path, task, seed, fidelity = job
    policy = make_source(SourceSpec(name, path), None, seed=seed)
    env = DoughEnv(task=task, action_mode="absolute", render_mode=None, fidelity=fidelity)
    world = EnvWorld(env)
    obs = world.reset(seed=seed)
    policy.reset()
    ious, times, cpu = [obs.iou], [], []
    done = False
    while not done:
        t0, c0 = time.perf_counter(), time.process_time()
        action = policy.act(obs)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        step = world.step(action)
        obs, done = step.observation, step.done
        ious.append(obs.iou)
    env.close()
    return name, task, ious, times, cpu


def _estimate(results: list, tasks: list[str], column: int, workers: int) -> float:
    """Minutes of a 3-attempt evaluation of ``tasks`` on ``workers`` processes: each task's mean seconds per
    decision (wall time: ``column`` 3, CPU time: 4) times its decisions. The CPU-time figure is what the run takes
    on as many otherwise idle cores (the planners use one thread)."""
    from lerobot_dough.envs.tasks import EVAL_TASKS

    total = 0.0
    for task in tasks:
        seconds = np.concatenate([r[column] for r in results if r[1] == task])
        total += float(seconds.mean()) * FULL_EVALUATION_ATTEMPTS * EVAL_TASKS[task].horizon
    return total / max(workers, 1) / 60


def main() -> None:
    from lerobot_dough.envs.tasks import EVAL_TASKS
    from lerobot_dough.planning.oracle import ORACLE_BUDGET
    from lerobot_dough.planning.world_model_mpc import WORLD_MODEL_BUDGET

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planners", default="oracle", help="comma-separated: oracle, wm_mpc")
    p.add_argument("--models-dir", default=None, help="train-world-model output folder (for wm_mpc)")
    p.add_argument("--oracle-budget", default=ORACLE_BUDGET.budget.replace(" ", ""))
    p.add_argument("--wm-budget", default=WORLD_MODEL_BUDGET.budget.replace(" ", ""))
    p.add_argument(
        "--reproject", default="none", help="wm_mpc: none | all | outside_dough (needs diffusion.safetensors)"
    )
    p.add_argument("--tasks", default=",".join(EVAL_TASKS))
    p.add_argument("--attempts", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--fidelity", default="fast")
    p.add_argument("--seed", type=int, default=1_000_000, help="start-state seed of the first attempt")
    args = p.parse_args()

    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = [t for t in tasks if t not in EVAL_TASKS]
    if unknown:
        p.error(f"unknown task(s) {unknown}; known: {list(EVAL_TASKS)}")
    paths: dict[str, str] = {"scripted": "scripted"}
    budgets: dict[str, str] = {"scripted": "-"}
    for planner in (s.strip() for s in args.planners.split(",") if s.strip()):
        if planner == "oracle":
            paths["oracle"] = f"oracle:budget={args.oracle_budget}"
            budgets["oracle"] = args.oracle_budget
        elif planner == "wm_mpc":
            if not args.models_dir:
                p.error("wm_mpc needs --models-dir (the folder with world_model.safetensors)")
            paths["wm_mpc"] = f"wm_mpc:{args.models_dir}:budget={args.wm_budget}:reproject={args.reproject}"
            budgets["wm_mpc"] = args.wm_budget + (
                "" if args.reproject == "none" else f" +U_psi {args.reproject}"
            )
        else:
            p.error(f"unknown planner {planner!r}: choose oracle, wm_mpc")

    jobs = [
        (name, path, task, args.seed + 1000 * a + i, args.fidelity)
        for name, path in paths.items()
        for i, task in enumerate(tasks)
        for a in range(args.attempts)
    ]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    if args.workers <= 1:
        results = [_attempt(job) for job in jobs]
    else:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(_attempt, jobs))
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()

    print(
        f"\n{len(tasks)} task(s) x {args.attempts} attempt(s), fidelity {args.fidelity}, {args.workers} worker(s); "
        f"wall time {wall:.0f} s; load average (1/5/15 min) before {load_before[0]:.1f}/{load_before[1]:.1f}/"
        f"{load_before[2]:.1f}, after {load_after[0]:.1f}/{load_after[1]:.1f}/{load_after[2]:.1f}\n"
    )
    header = [
        "planner",
        "budget (C x H x I)",
        "s/decision mean",
        "max",
        "CPU s/decision",
        *tasks,
        "sum",
        "3-attempt est.",
        "idle est.",
    ]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for name in paths:
        mine = [r for r in results if r[0] == name]
        times = np.concatenate([r[3] for r in mine])
        per_task = [np.mean([r[2][-1] - r[2][0] for r in mine if r[1] == t]) for t in tasks]
        wall_est, idle_est = (_estimate(mine, tasks, col, args.workers) for col in (3, 4))
        cpu = np.concatenate([r[4] for r in mine])
        print(
            f"| {name} | {budgets[name]} | {times.mean():.3f} | {times.max():.3f} | {cpu.mean():.3f} | "
            + " | ".join(f"{v:+.3f}" for v in per_task)
            + f" | {sum(per_task):+.3f} | {wall_est:.1f} min | {idle_est:.1f} min |"
        )


if __name__ == "__main__":
    main()
