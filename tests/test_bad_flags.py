"""A bad choice-valued flag ends a command with its name and exit code 2, before any work and without a
traceback (the way argparse reports a bad option)."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_documented_commands import run_dough


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["pretrain", "--dataset.repo_id=local/none", "--loss=cosine"],
            "loss must be one of ('ntxent', 'triplet')",
        ),
        (
            ["augment", "--source_repo_id=local/a", "--output_repo_id=local/b", "--method=mixup"],
            "--method must be one of ['all', 'crop', 'model'], got 'mixup'",
        ),
        (
            ["augment", "--source_repo_id=local/a", "--output_repo_id=local/b", "--crop_vertical=top"],
            "--crop_vertical must be 'table' or 'random', got 'top'",
        ),
        (["train-world-model", "--repo_id=local/none", "--which=both_"], "--which must be both, dynamics or"),
        (["evaluate", "--tasks=[place_r,fold]"], "unknown evaluation task(s) ['fold']"),
        (["evaluate", "--split=final"], "--split must be one of ['dev', 'test'], got 'final'"),
        (["evaluate", "--task_set=all"], "--task_set must be one of ['practised', 'heldout'], got 'all'"),
        (
            ["evaluate", "--split=test", "--tasks=[dent@dev_left]"],
            "unknown evaluation task(s) ['dent@dev_left']",
        ),
    ],
    ids=[
        "pretrain-loss",
        "augment-method",
        "augment-crop_vertical",
        "wm-which",
        "evaluate-tasks",
        "evaluate-split",
        "evaluate-task_set",
        "evaluate-variant-of-another-split",
    ],
)
def test_a_bad_choice_is_named_without_a_traceback(args: list[str], message: str, tmp_path: Path) -> None:
    proc = run_dough(args, cwd=tmp_path)
    assert proc.returncode == 2, (proc.stdout[-2000:], proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert message in proc.stderr, proc.stderr[-3000:]
    assert not any(tmp_path.rglob("*.parquet"))  # nothing was written
