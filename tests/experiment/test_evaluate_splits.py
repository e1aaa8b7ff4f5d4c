"""The evaluation's splits and task sets: which tasks and start-state seeds a configuration evaluates."""

from __future__ import annotations

import pytest

from lerobot_dough.envs.task_variants import HELDOUT_SEED_OFFSET, SPLIT_SEEDS, heldout_tasks
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.experiment.evaluate import EvaluateConfig, _jobs, selected_tasks, start_seed
from lerobot_dough.sources.factory import SourceSpec
from lerobot_dough.utils.errors import DoughUserError


def test_the_task_sets_of_each_split() -> None:
    assert selected_tasks(EvaluateConfig()) == list(EVAL_TASKS)  # the default: dev, practised
    assert selected_tasks(EvaluateConfig(split="test", task_set="practised")) == list(EVAL_TASKS)
    for split in ("dev", "test"):
        assert selected_tasks(EvaluateConfig(split=split, task_set="heldout")) == list(heldout_tasks(split))
    # a task id: itself in the practised set, its variants in the held-out set; a variant id: itself and its task
    cfg = EvaluateConfig(split="test", task_set="heldout", tasks=["dent"])
    assert selected_tasks(cfg) == [t for t in heldout_tasks("test") if t.startswith("dent@")]
    for task_set, expected in (("practised", ["dent"]), ("heldout", ["dent@test_left"])):
        cfg = EvaluateConfig(split="test", task_set=task_set, tasks=["dent@test_left"])
        assert selected_tasks(cfg) == expected
    with pytest.raises(
        DoughUserError, match=r"unknown evaluation task\(s\) \['dent@dev_left'\] for split 'test'"
    ):
        selected_tasks(EvaluateConfig(split="test", tasks=["dent@dev_left"]))
    with pytest.raises(ValueError, match="--split must be one of"):
        EvaluateConfig(split="final")
    with pytest.raises(ValueError, match="--task_set must be one of"):
        EvaluateConfig(task_set="all")


def test_the_practised_seeds_are_todays_and_the_held_out_ones_their_own() -> None:
    """dev's practised attempts keep the seeds the presets used (base 1000000 + 1000 a + i), so the same seeds give
    the same IoUs; the held-out variants and the test split start from seeds of their own."""
    specs = [SourceSpec.parse("scripted=scripted")]

    def seeds(**kw) -> dict[tuple[str, int], int]:
        cfg = EvaluateConfig(n_attempts=2, save_gifs=False, **kw)
        return {(j.task, j.attempt): j.seed for j in _jobs(cfg, specs, selected_tasks(cfg), None)}

    today = {(t, a): 1_000_000 + 1000 * a + i for i, t in enumerate(EVAL_TASKS) for a in range(2)}
    assert seeds() == today == seeds(seed=1_000_000)
    heldout = seeds(task_set="heldout")
    assert min(heldout.values()) == SPLIT_SEEDS["dev"] + HELDOUT_SEED_OFFSET
    assert not set(heldout.values()) & set(today.values())
    test = {**seeds(split="test"), **seeds(split="test", task_set="heldout")}
    assert min(test.values()) == start_seed(EvaluateConfig(split="test")) == SPLIT_SEEDS["test"]
    assert not set(test.values()) & (set(today.values()) | set(heldout.values()))


def test_documented_held_out_evaluation_runs_the_variants(tmp_path) -> None:
    """docs/tasks.md's held-out evaluation, typed as documented: the reference script on Dent's 4 test variants."""
    import csv
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1]))
    from test_documented_commands import _documented_block, _ok, run_dough

    (command,) = _documented_block("tasks.md", "## Held-out variants and the evaluation splits")
    assert command[:2] == ["lerobot-dough", "evaluate"] and "--task_set=heldout" in command
    _ok(run_dough(command[1:], tmp_path))
    with (tmp_path / "outputs" / "evaluate_heldout" / "attempts.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["task"] for r in rows] == [t for t in heldout_tasks("test") if t.startswith("dent@")]
    assert all(float(r["iou_last"]) > float(r["iou_s0"]) for r in rows)  # each variant's script gains
    assert (
        "| Policy | dent@test_left | dent@test_right | dent@test_high | dent@test_narrow | Sum |"
        in (tmp_path / "outputs" / "evaluate_heldout" / "table_6_3_last_state.md").read_text()
    )
