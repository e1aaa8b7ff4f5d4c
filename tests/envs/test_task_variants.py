"""Held-out task variants and the evaluation splits: outside the practice distribution, still solvable."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.constants import PRACTICE_BORDER, PRACTICE_MAX_LIFT, PRACTICE_MAX_SHIFT, TABLE_ROW_FRACTION
from lerobot_dough.dataset import practice
from lerobot_dough.envs.dough_env import DoughEnv, scripted_rollout, task_horizon
from lerobot_dough.envs.task_variants import (
    SPLIT_SEEDS,
    SPLITS,
    base_task,
    get_task,
    heldout_tasks,
    is_task_id,
    split_tasks,
)
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward.goals import offset_bounds

VARIANTS = [t for split in SPLITS for t in heldout_tasks(split).values()]


def _area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _start(task) -> tuple[float, ...]:
    return (
        *np.concatenate([p.points.ravel() for p in task.layout.pieces]).round(6),
        *task.gripper,
        task.goal_offset,
    )


def _width(task) -> float:
    xs = np.concatenate([p.points[:, 0] for p in task.layout.pieces])
    return float(xs.max() - xs.min())


def test_each_split_has_four_variants_of_every_task_and_its_own() -> None:
    for split in SPLITS:
        tasks = heldout_tasks(split)
        assert [base_task(t) for t in tasks] == [t for t in EVAL_TASKS for _ in range(4)]
        assert all(t.startswith(f"{base_task(t)}@{split}_") for t in tasks)
        assert heldout_tasks(split) == tasks  # a fixed table: the same every call
    dev, test = heldout_tasks("dev"), heldout_tasks("test")
    assert not set(dev) & set(test)
    # the test split's start states are its own, not the development split's under other names
    starts = {_start(t) for t in dev.values()}
    assert not any(_start(t) in starts for t in test.values())
    assert split_tasks("test", "practised") == EVAL_TASKS
    assert SPLIT_SEEDS["dev"] == 1_000_000 and abs(SPLIT_SEEDS["test"] - SPLIT_SEEDS["dev"]) >= 1_000_000
    with pytest.raises(ValueError, match="unknown evaluation split 'final'"):
        heldout_tasks("final")
    with pytest.raises(ValueError, match="unknown task set 'all'"):
        split_tasks("dev", "all")


@pytest.mark.parametrize("task", VARIANTS, ids=[t.task_id for t in VARIANTS])
def test_a_variant_lies_outside_the_practice_distribution(task) -> None:
    """Measured on the start state itself: the practice moves the whole scene by at most MAX_SHIFT, the gripper's
    height by at most MAX_LIFT, and never the goal against the dough or the dough's size."""
    base = EVAL_TASKS[base_task(task.task_id)]
    shift = task.gripper[0] - base.gripper[0]
    lift = task.gripper[1] - base.gripper[1]
    goal_against_dough = task.goal_offset - base.goal_offset - shift
    size = _width(task) / _width(base)
    outside = (
        abs(shift) > PRACTICE_MAX_SHIFT + 1e-9,
        abs(lift) > PRACTICE_MAX_LIFT + 1e-9,
        abs(goal_against_dough) > 0.05,
        abs(size - 1.0) > 0.05,
    )
    assert any(outside), (shift, lift, goal_against_dough, size)
    # ... and inside the image and the goal's bounds, the dough on the table at the task's own area
    xs = np.concatenate([p.points[:, 0] for p in task.layout.pieces])
    assert xs.min() >= PRACTICE_BORDER and xs.max() <= 1.0 - PRACTICE_BORDER
    low, high = offset_bounds(task.goal_name)
    assert low <= task.goal_offset <= high
    for piece, ref in zip(task.layout.pieces, base.layout.pieces, strict=True):
        assert piece.points[:, 1].max() == pytest.approx(TABLE_ROW_FRACTION)
        assert _area(piece.points) == pytest.approx(_area(ref.points), rel=1e-6)
    # the script moved with the scene, not clipped at a border
    dx = [a[0] - b[0] for a, b in zip(task.script, base.script, strict=True)]
    assert dx[0] == pytest.approx(shift) and task.horizon == base.horizon


@pytest.mark.parametrize("task", VARIANTS, ids=[t.task_id for t in VARIANTS])
def test_a_variants_reference_script_gains_iou_in_the_simulator(task) -> None:
    ious = scripted_rollout(task.task_id, seed=0, fidelity="fast")
    assert ious.shape == (len(task.script) + 1,)
    assert ious[-1] > ious[0] + 0.002, ious


def test_doughenv_starts_a_variant_from_its_own_start_state() -> None:
    task = get_task("place_r@test_left")
    assert is_task_id("place_r@test_left") and not is_task_id("place_r@final_left")
    env = DoughEnv(task="place_r@test_left", fidelity="fast", render_mode=None)
    try:
        obs, info = env.reset(seed=0)
        np.testing.assert_array_equal(obs["environment_state"], task.goal())
        np.testing.assert_allclose(obs["agent_pos"], task.gripper, atol=1e-6)
        assert info["task"] == "place_r@test_left" and info["goal_offset"] == pytest.approx(task.goal_offset)
        assert env.episode_length == task_horizon("place_r@test_left") == 10
        assert "Held-out variant (test split)" in env.task_description
    finally:
        env.close()
    with pytest.raises(ValueError, match="held-out variant"):
        DoughEnv(task="place_r@test_sideways")
    with pytest.raises(ValueError, match="unknown evaluation task 'fold'"):
        get_task("fold")


def test_practice_starts_stay_inside_what_the_variants_leave_out() -> None:
    """The practice's own draws never reach a variant's shift or lift (the bound the variants are built on)."""
    rng = np.random.default_rng(0)
    for index in range(200):
        start = practice.practice_start(index, rng)
        assert abs(start.shift) <= PRACTICE_MAX_SHIFT
        assert abs(start.gripper[1] - start.task.gripper[1]) <= PRACTICE_MAX_LIFT + 1e-9
        assert start.goal_offset - start.shift == pytest.approx(start.task.goal_offset)


def test_the_env_config_takes_a_variant_for_its_processors_but_names_why_it_has_no_gym_id() -> None:
    from lerobot_dough.envs.configuration_dough import DoughEnvConfig

    cfg = DoughEnvConfig(task="dent@test_left")
    assert cfg.horizon == 10 and cfg.get_env_processors()[0] is not None
    with pytest.raises(ValueError, match="not a registered gym id"):
        _ = cfg.gym_id
    with pytest.raises(ValueError, match="unknown dough task"):
        DoughEnvConfig(task="dent@test_sideways")


def test_the_planners_count_a_variants_steps_left_from_its_horizon() -> None:
    from lerobot_dough.planning.receding import steps_left

    assert steps_left("merge@test_left", 48) == steps_left("merge", 48) == 2
    assert steps_left("dent@dev_left", 9) == 1 and steps_left("dent@nope_left", 9) is None
