"""The 8 evaluation tasks of Table 6.2: definitions, reproducible start states, and scripted solutions."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.constants import ABS_ACTION_HIGH, ABS_ACTION_LOW, GOAL_NAMES, TABLE_ROW_FRACTION
from lerobot_dough.envs.dough_env import DoughEnv, scripted_rollout
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward.goals import goal_area
from lerobot_dough.reward.iou import iou


def test_the_eight_tasks_of_table_6_2() -> None:
    assert list(EVAL_TASKS) == ["place_r", "place_l", "dent", "cut", "smooth", "push", "merge", "snail"]
    titles = [t.title for t in EVAL_TASKS.values()]
    assert titles == ["Place R", "Place L", "Dent", "Cut", "Smooth", "Push", "Merge", "Snail"]
    assert [t.number for t in EVAL_TASKS.values()] == list(range(1, 9))
    assert [t.horizon for t in EVAL_TASKS.values()] == [10] * 6 + [50] * 2
    assert len(EVAL_TASKS["merge"].layout.pieces) == 2


@pytest.mark.parametrize("task", list(EVAL_TASKS.values()), ids=list(EVAL_TASKS))
def test_task_definition_is_consistent(task) -> None:
    assert task.goal_name in GOAL_NAMES and task.description
    goal = task.goal()
    assert goal.any()
    for piece in task.layout.pieces:  # resting on the table
        assert piece.points[:, 1].max() == pytest.approx(TABLE_ROW_FRACTION)
    area = sum(
        0.5
        * abs(
            float(
                np.dot(p.points[:, 0], np.roll(p.points[:, 1], -1))
                - np.dot(p.points[:, 1], np.roll(p.points[:, 0], -1))
            )
        )
        for p in task.layout.pieces
    )
    assert area == pytest.approx(goal_area(task.goal_name), rel=0.12)  # the dough can fill the goal
    script = np.array(task.script)
    assert 1 <= len(script) <= task.horizon
    assert np.all(script >= ABS_ACTION_LOW) and np.all(script <= ABS_ACTION_HIGH)
    assert set(script[:, 2]) <= {-1.0, 0.0, 1.0}


def test_start_states_are_reproducible_and_leave_room_to_improve() -> None:
    env = DoughEnv(task="dent", action_mode="absolute", fidelity="fast")
    first, info = env.reset(seed=5)
    again, _info_again = env.reset(seed=5)
    np.testing.assert_array_equal(first["pixels"], again["pixels"])
    _, info_other = env.reset(seed=6)  # another seed: other particle jitter and curtain, the same dough shape
    assert iou(info["mask"], info_other["mask"]) > 0.9
    assert abs(info["iou"] - info_other["iou"]) < 0.05
    for task in ("place_r", "cut", "merge"):
        _, info = DoughEnv(task=task, fidelity="fast").reset(seed=0)
        assert info["iou"] < 0.7, task


@pytest.mark.slow
@pytest.mark.parametrize(("task", "min_gain"), [("merge", 0.3), ("push", 0.1)])
def test_scripted_solution_improves_iou_clearly(task: str, min_gain: float) -> None:
    ious = scripted_rollout(task, seed=0)  # the real simulator at default fidelity
    assert ious.shape == (len(EVAL_TASKS[task].script) + 1,)
    assert ious[-1] - ious[0] > min_gain, ious


def test_scripted_rollout_rejects_unknown_tasks() -> None:
    with pytest.raises(ValueError, match="unknown evaluation task"):
        scripted_rollout("circle")


def test_reward_mask_segments_the_simulated_dough() -> None:
    env = DoughEnv(task="merge", fidelity="fast")  # gripper starts beside the dough: no occlusion
    _, info = env.reset(seed=0)
    assert iou(info["mask"], env.cell.dough_mask_truth()) > 0.95
