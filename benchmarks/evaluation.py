"""Cost of `lerobot-dough evaluate`'s attempts: today's code (a git ref, default ``main``) against this tree's.

The baseline is the package as committed at ``--baseline-ref``, unpacked with ``git archive`` into a temporary
folder and imported from there (``PYTHONPATH`` first) in a child process; this tree's code runs in another
child. Both children run the same attempts (``experiment.evaluate._Job``, one worker, fidelity fast, the study's
start-state seeds), one after the other per case, and report each attempt's IoUs and CPU seconds; the table
says whether every IoU is bit-for-bit the same. Today's code writes a GIF per attempt; the new code is timed
with a GIF (``gifs=all``) and without (what ``gifs=first_seed`` leaves most attempts).

The projection scales the measured CPU seconds to the study preset's evaluate stage (one task set): 1104 policy
attempts (120 pi_random, 24 scripted, 960 IQL / BC: each kind at its measured cost per attempt), 240 of them
with a GIF under first_seed (12 report groups of 50 policies; today all), and 480 decisions each of the oracle
and wm_mpc (their GIFs included; the study's own planner seconds from its attempts.csv, times the ratio
measured here), divided by the 2 workers. The schedule table replays the study's own
attempts.csv (decision times, plus the study's ~1.5 s per policy attempt for the rest) through a 2-worker pool
in today's job order and longest first.

    python benchmarks/evaluation.py [--random-root DIR --random-repo-id ID] [--checkpoint DIR]
        [--models-dir DIR] [--tasks ...] [--planner-tasks dent,cut] [--attempts 1] [--baseline-ref main]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: The study preset's evaluate stage (configs/experiment/study.yaml; docs/results/study/evaluate/attempts.csv).
STUDY_POLICY_ATTEMPTS = 1104
STUDY_GIF_ATTEMPTS_FIRST_SEED = 240
STUDY_PLANNER_DECISIONS = 480
STUDY_WORKERS = 2
STUDY_SEED = 1_000_000

#: Run in each child: the jobs, each attempt's IoUs and CPU / wall seconds (the source's loading included).
CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(1)
from lerobot_dough.experiment import evaluate as ev
from lerobot_dough.sources.factory import SourceSpec
jobs = json.loads(sys.argv[1])
out = []
for j in jobs:
    job = ev._Job(SourceSpec(j["name"], j["path"]), j["task"], j["attempt"], j["seed"], j["gif"],
                  tuple(j["random"]) if j["random"] else None, "fast")
    c0, t0 = time.process_time(), time.perf_counter()
    res = ev._run_attempt(job)
    out.append({"cpu": time.process_time() - c0, "wall": time.perf_counter() - t0, "ious": list(res.ious),
                "decisions": len(res.decision_seconds)})
print("RESULT " + json.dumps(out))
"""


def _baseline_tree(ref: str, folder: Path) -> Path:
    """The package at ``ref`` unpacked into ``folder`` (no worktree: nothing is added to the repository)."""
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", ref, "lerobot_dough"], check=True, capture_output=True
    ).stdout
    folder.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def _run(jobs: list[dict], pythonpath: Path, gif_dir: Path, gif: bool) -> list[dict]:
    for k, j in enumerate(jobs):
        j["gif"] = str(gif_dir / f"{k}.gif") if gif else None
    env = {**os.environ, "PYTHONPATH": str(pythonpath), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(jobs)],
        env=env,
        capture_output=True,
        text=True,
        cwd=pythonpath,
    )
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if proc.returncode or not line:
        raise SystemExit(f"child failed ({pythonpath}):\n{proc.stderr[-3000:]}")
    return json.loads(line[0][len("RESULT ") :])


def _makespan(durations: list[float], workers: int) -> float:
    """Wall time of a pool that hands each job, in order, to the first free worker."""
    free = [0.0] * workers
    for d in durations:
        k = int(np.argmin(free))
        free[k] += d
    return max(free)


def schedule_table(attempts_csv: Path, policy_overhead: float) -> None:
    """Today's job order against longest-first, on the study's measured decision times (attempts.csv) plus
    ``policy_overhead`` seconds per attempt for the rest (env, simulator, rendering)."""
    import csv

    from lerobot_dough.envs.tasks import EVAL_TASKS

    rows = list(csv.DictReader(attempts_csv.open()))
    names = list(dict.fromkeys(r["policy"] for r in rows))
    # the pipeline's order: policies, then the planners (their rows come last in the study's list)
    planners = [n for n in names if n in ("oracle", "wm_mpc")]
    names = [n for n in names if n not in planners] + planners
    jobs = []
    for name in names:
        for r in (r for r in rows if r["policy"] == name):
            seconds = int(r["decisions"]) * float(r["seconds_per_decision"]) + policy_overhead * (
                name not in planners
            )
            jobs.append((int(name in planners), EVAL_TASKS[r["task"]].horizon, seconds))
    today = _makespan([j[2] for j in jobs], STUDY_WORKERS)
    longest = _makespan([j[2] for j in sorted(jobs, key=lambda j: j[:2], reverse=True)], STUDY_WORKERS)
    total = sum(j[2] for j in jobs)
    print(
        f"\nSchedule on {STUDY_WORKERS} workers, the study's attempts ({len(jobs)}, {total:.0f} s of work):\n"
    )
    print("| order | wall s | idle worker-s at the end |\n|---|---|---|")
    for label, wall in (("today (policies, then planners)", today), ("longest first (new)", longest)):
        print(f"| {label} | {wall:.0f} | {STUDY_WORKERS * wall - total:.0f} |")


#: The study's policy attempts by kind: pi_random (5 seeds), the scripts, the IQL / BC checkpoints (40).
STUDY_ATTEMPTS_BY_KIND = {"random": 120, "scripted": 24, "iql": 960}


def _study_planner_seconds() -> dict[str, float]:
    """The planners' decision seconds in the committed study (docs/results/study/evaluate/attempts.csv)."""
    import csv

    path = REPO / "docs" / "results" / "study" / "evaluate" / "attempts.csv"
    if not path.is_file():
        return {}
    out: dict[str, float] = {}
    for r in csv.DictReader(path.open()):
        if r["policy"] in ("oracle", "wm_mpc"):
            out[r["policy"]] = out.get(r["policy"], 0.0) + int(r["decisions"]) * float(
                r["seconds_per_decision"]
            )
    return out


def project(per_attempt: dict[str, tuple[float, float, float]]) -> None:
    """The study's evaluate stage from the measured CPU seconds per attempt (policies) or per decision
    (planners): (today with a GIF, new with a GIF, new without), each policy kind weighted by its study
    attempts (a kind not measured is left out and its attempts spread over the others)."""
    kinds: dict[str, list[tuple[float, float, float]]] = {}
    for name, cost in per_attempt.items():
        kind = "random" if name.startswith("random") else "iql" if name.startswith("iql") else name
        if kind in STUDY_ATTEMPTS_BY_KIND:
            kinds.setdefault(kind, []).append(cost)
    weight = sum(STUDY_ATTEMPTS_BY_KIND[k] for k in kinds)
    pol_old = pol_gif = pol_new = 0.0
    for kind, costs in kinds.items():
        w = STUDY_ATTEMPTS_BY_KIND[kind] / weight
        pol_old += w * float(np.mean([c[0] for c in costs]))
        pol_gif += w * float(np.mean([c[1] for c in costs]))
        pol_new += w * float(np.mean([c[2] for c in costs]))
    gif_share = STUDY_GIF_ATTEMPTS_FIRST_SEED / STUDY_POLICY_ATTEMPTS
    lines = [
        (
            f"policies ({STUDY_POLICY_ATTEMPTS} attempts)",
            STUDY_POLICY_ATTEMPTS * pol_old,
            STUDY_POLICY_ATTEMPTS * (gif_share * pol_gif + (1 - gif_share) * pol_new),
        )
    ]
    measured = _study_planner_seconds()
    for planner in ("oracle", "wm_mpc"):
        if planner in per_attempt:
            o, g, _ = per_attempt[planner]
            # the study's own planner seconds where known (its tasks' mix: the 50-step tasks cost most), scaled
            # by the ratio measured here; else the measured seconds per decision
            today = measured.get(planner, STUDY_PLANNER_DECISIONS * o)
            lines.append((f"{planner} ({STUDY_PLANNER_DECISIONS} decisions)", today, today * g / o))
    print("\nStudy projection (CPU seconds; wall = CPU / 2 workers):\n")
    print("| part | today CPU s | new CPU s | ratio |")
    print("|---|---|---|---|")
    for part, o, n in lines:
        print(f"| {part} | {o:.0f} | {n:.0f} | {o / n:.2f} |")
    to, tn = sum(x[1] for x in lines), sum(x[2] for x in lines)
    print(
        f"| evaluate stage, wall on {STUDY_WORKERS} workers | {to / STUDY_WORKERS:.0f} | {tn / STUDY_WORKERS:.0f} "
        f"| {to / tn:.2f} |"
    )
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline-ref", default="main", help="git ref of today's code")
    p.add_argument("--random-root", default=None, help="a D_src dataset folder for pi_random")
    p.add_argument("--random-repo-id", default="local/src")
    p.add_argument("--checkpoint", action="append", default=[], help="an IQL pretrained_model folder")
    p.add_argument("--models-dir", default=None, help="train-world-model output folder (wm_mpc)")
    p.add_argument("--tasks", default="place_r,place_l,merge,dent,cut,smooth,push,snail")
    p.add_argument(
        "--planner-tasks", default="dent,cut", help="the planners' tasks (a decision costs seconds)"
    )
    p.add_argument("--oracle-budget", default="24x3x2", help="the study's default budget")
    p.add_argument("--attempts", type=int, default=1)
    args = p.parse_args()

    tasks = [t for t in args.tasks.split(",") if t]
    planner_tasks = [t for t in args.planner_tasks.split(",") if t]
    random = [args.random_repo_id, args.random_root] if args.random_root else None
    cases: list[tuple[str, str, list[str]]] = [("scripted", "scripted", tasks)]
    if random:
        cases.append(("random_s0", "random", tasks))
    cases += [(f"iql{k}", path, tasks) for k, path in enumerate(args.checkpoint)]
    cases.append(("oracle", f"oracle:budget={args.oracle_budget}", planner_tasks))
    if args.models_dir:
        cases.append(("wm_mpc", f"wm_mpc:{args.models_dir}", planner_tasks))

    from lerobot_dough.envs.tasks import EVAL_TASKS

    order = list(EVAL_TASKS)
    rows, identical = [], True
    per_attempt: dict[str, tuple[float, float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = _baseline_tree(args.baseline_ref, Path(tmp) / "base")
        gifs = Path(tmp) / "gifs"
        gifs.mkdir()
        for name, path, case_tasks in cases:
            jobs = [
                {"name": name, "path": path, "task": t, "attempt": a, "random": random,
                 "seed": STUDY_SEED + 1000 * a + order.index(t)}
                for t in case_tasks for a in range(args.attempts)
            ]  # fmt: skip
            old = _run([dict(j) for j in jobs], base, gifs, gif=True)
            new_gif = _run([dict(j) for j in jobs], REPO, gifs, gif=True)
            new = _run([dict(j) for j in jobs], REPO, gifs, gif=False)
            same = all(o["ious"] == n["ious"] == g["ious"] for o, n, g in zip(old, new, new_gif, strict=True))
            identical &= same
            decisions = sum(r["decisions"] for r in old)
            cpu = [sum(r["cpu"] for r in runs) for runs in (old, new_gif, new)]
            unit = decisions if name in ("oracle", "wm_mpc") else len(jobs)
            per_attempt[name] = tuple(c / unit for c in cpu)  # type: ignore[assignment]
            rows.append((name, len(jobs), decisions, *cpu, same))

    print(f"\nload average before the table: {os.getloadavg()[0]:.1f} (CPU seconds: comparable under load)\n")
    print(
        "| case | attempts | decisions | today CPU s (GIF each) | new CPU s (GIF) | new CPU s (no GIF) | ratio "
        "today / new (GIF) | ratio today / new (no GIF) | IoUs identical |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, n, d, old, gif, plain, same in rows:
        print(
            f"| {name} | {n} | {d} | {old:.2f} | {gif:.2f} | {plain:.2f} | {old / gif:.2f} | {old / plain:.2f} "
            f"| {'yes' if same else 'NO'} |"
        )
    project(per_attempt)
    print(f"\nEvery attempt's IoUs bit-for-bit the same: {'yes' if identical else 'NO'}")
    study = REPO / "docs" / "results" / "study" / "evaluate" / "attempts.csv"
    if study.is_file():
        schedule_table(study, 1.5)


if __name__ == "__main__":
    main()
