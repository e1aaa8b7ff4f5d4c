"""docs/planning.md's commands, run as a user runs them: the console script and the benchmark, in subprocesses.

The flags are the documented ones; only the task list, the attempts, the workers and the planning budgets are
made small, and the world model is a tiny untrained one.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import torch

from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

from .conftest import TINY, save_world_model

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]


def _run(args: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    proc = subprocess.run(
        args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-5000:])
    return proc


def _models(cwd: Path) -> Path:
    torch.manual_seed(0)
    return save_world_model(WorldModel(WorldModelConfig(**TINY)), cwd / "outputs" / "models")


def test_documented_evaluate_runs_both_planners(tmp_path: Path) -> None:
    _models(tmp_path)
    _run(
        [
            str(BIN / "lerobot-dough"),
            "evaluate",
            "--policies=[oracle=oracle:budget=4x1x1, wm_mpc=wm_mpc:outputs/models:budget=4x1x1, "
            "scripted=scripted]",
            "--fidelity=fast",
            "--output_dir=outputs/evaluate_planners",
            "--tasks=[dent]",
            "--n_attempts=1",
            "--workers=1",
            "--save_gifs=false",
        ],
        tmp_path,
    )
    out = tmp_path / "outputs" / "evaluate_planners"
    results = json.loads((out / "results.json").read_text())
    assert sorted(r["policy"] for r in results) == ["oracle", "scripted", "wm_mpc"]
    assert all(len(r["ious"]) == 11 for r in results)  # s_0 and the 10 steps of the dent task
    oracle = next(r for r in results if r["policy"] == "oracle")
    assert oracle["ious"][-1] > oracle["ious"][0]
    assert all(len(r["decision_seconds"]) == 10 for r in results)
    with (out / "attempts.csv").open() as f:
        rows = {r["policy"]: r for r in csv.DictReader(f)}
    assert rows["oracle"]["decisions"] == "10" and float(rows["oracle"]["seconds_per_decision"]) > 0
    table = (out / "table_6_3_last_state.md").read_text()
    assert "| oracle |" in table and "| wm_mpc |" in table


def test_documented_budget_option_and_benchmark(tmp_path: Path) -> None:
    _models(tmp_path)
    proc = _run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "planners.py"),
            "--planners",
            "oracle,wm_mpc",
            "--models-dir",
            "outputs/models",
            "--tasks",
            "cut",
            "--attempts",
            "1",
            "--workers",
            "1",
            "--oracle-budget",
            "4x1x1",
            "--wm-budget",
            "4x1x1",
        ],
        tmp_path,
    )
    rows = {line.split("|")[1].strip(): line for line in proc.stdout.splitlines() if line.startswith("| ")}
    assert set(rows) >= {"planner", "scripted", "oracle", "wm_mpc"}
    assert "| 4x1x1 |" in rows["oracle"] and "| 4x1x1 |" in rows["wm_mpc"]
    assert "load average" in proc.stdout
