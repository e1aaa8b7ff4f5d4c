"""Practice episodes: the evaluation tasks' start states, shifted, and played by the demonstrator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lerobot_dough.dataset.demonstrator import WARMUP_SHARE, PlayerProfile, ScriptedDemonstrator
from lerobot_dough.dataset.practice import MAX_SHIFT, practice_start, practice_task
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward import compute_reward, offset_bounds


def test_practice_cycles_through_the_tasks_and_shifts_the_whole_scene() -> None:
    assert [practice_task(p).task_id for p in range(9)] == [*EVAL_TASKS, "place_r"]
    shifts = []
    for p in range(40):
        start = practice_start(p, np.random.default_rng(p))
        task = start.task
        shifts.append(start.shift)
        assert abs(start.shift) <= MAX_SHIFT + 1e-12
        for moved, piece in zip(start.layout.pieces, task.layout.pieces, strict=True):
            np.testing.assert_allclose(moved.points, piece.points + np.array([start.shift, 0.0]))
            assert moved.points[:, 0].min() > 0.0 and moved.points[:, 0].max() < 1.0
        assert start.gripper[0] == pytest.approx(np.clip(task.gripper[0] + start.shift, 0.0, 1.0))
        assert start.gripper[2:].tolist() == list(task.gripper[2:])  # same orientation and opening
        low, high = offset_bounds(task.goal_name)
        assert low <= start.goal_offset <= high
        assert start.goal_offset == pytest.approx(task.goal_offset + start.shift)
    assert np.std(shifts) > 0.02  # shifted, not the evaluation's exact start
    again = practice_start(5, np.random.default_rng(5))
    assert again.shift == practice_start(5, np.random.default_rng(5)).shift


def test_every_other_round_of_the_tasks_takes_the_shortcut_down() -> None:
    n = len(EVAL_TASKS)
    flags = [practice_start(p, np.random.default_rng(p)).shortcuts for p in range(4 * n)]
    assert flags == [False] * n + [True] * n + [False] * n + [True] * n  # each task both ways, in turn


def test_every_other_pair_of_rounds_carries_in_two_moves() -> None:
    n = len(EVAL_TASKS)
    starts = [practice_start(p, np.random.default_rng(p)) for p in range(8 * n)]
    hops = [s.carry_hops for s in starts]
    assert hops == ([1] * 2 * n + [2] * 2 * n) * 2
    # ... crossed with the shortcut: every task is played each of the four ways
    assert {(s.shortcuts, s.carry_hops) for s in starts[: 4 * n]} == {
        (a, b) for a in (False, True) for b in (1, 2)
    }


def test_warmup_moves_shrink_with_the_step_limit() -> None:
    full = [PlayerProfile.sample(np.random.default_rng(s)) for s in range(20)]
    short = [PlayerProfile.sample(np.random.default_rng(s), step_limit=10) for s in range(20)]
    assert min(p.warmup_moves for p in full) >= 6
    for a, b in zip(full, short, strict=True):
        assert b.warmup_moves == min(a.warmup_moves, 10 // WARMUP_SHARE) == 2
        assert (a.satisfied_iou, a.patience) == (b.satisfied_iou, b.patience)  # only the warm-up changes
    assert PlayerProfile.sample(np.random.default_rng(0), step_limit=200) == full[0]


@pytest.mark.timeout(120)
def test_the_demonstrator_carries_the_block_of_a_place_practice_episode() -> None:
    """Practice episode 0 imitates Place R: within the task's 10 actions the player grips the block, carries
    it right and puts it down, so the IoU with the goal rises well above the start's."""
    from lerobot_dough.sim import DoughCell
    from lerobot_dough.sim.config import CellConfig

    rng = np.random.default_rng(0)
    start = practice_start(0, rng)
    cell = DoughCell(CellConfig.preset("fast").validate(), seed=0)
    cell.reset(start.layout, start.gripper, seed=1)
    goal = start.goal()
    profile = PlayerProfile.sample(rng, step_limit=start.task.horizon)
    demo = ScriptedDemonstrator(dataclasses.replace(profile, warmup_moves=0), rng)  # as collect plays it
    demo.reset()
    image = cell.render()
    first = iou = compute_reward(image, goal).iou
    for _ in range(start.task.horizon):
        cell.step(demo.next_action(image, goal, cell.gripper_state).action)
        image = cell.render()
        iou = compute_reward(image, goal).iou
        if demo.wants_next_goal(iou):
            break
    assert first < 0.3 and iou > first + 0.3, (first, iou)


def test_a_satisfied_practice_player_holds_still_and_the_shape_stays(tmp_path) -> None:
    """Practice episode 2 imitates Dent (two actions solve it): the recorded episode ends with
    PRACTICE_HOLD_STEPS actions equal to the gripper's state, and the reward does not change over them."""
    from lerobot_dough.constants import REWARD
    from lerobot_dough.dataset.collect import PRACTICE_HOLD_STEPS, CollectConfig, collect
    from lerobot_dough.dataset.loading import load_dough_dataset

    root = tmp_path / "ds"
    cfg = CollectConfig(repo_id="local/hold", root=str(root), goals=("block",), num_episodes=1, workers=1)
    collect(dataclasses.replace(cfg, practice_episodes=3, max_steps=1))
    ds = load_dough_dataset("local/hold", root=root)
    cols = ds.hf_dataset.with_format("numpy")[:]
    episode = np.asarray(cols["episode_index"]).reshape(-1)
    dent = int(episode.max())  # the last one recorded: practice episode 2
    action = np.asarray(cols["action"])[episode == dent]
    state = np.asarray(cols["observation.state"])[episode == dent]
    reward = np.asarray(cols[REWARD]).reshape(-1)[episode == dent]
    assert len(action) > PRACTICE_HOLD_STEPS
    held = slice(-PRACTICE_HOLD_STEPS, None)
    np.testing.assert_allclose(action[held], state[held], atol=1e-6)
    assert not np.allclose(action[0], state[0], atol=1e-3)  # the player acted before
    np.testing.assert_allclose(reward[held], reward[-PRACTICE_HOLD_STEPS - 1], atol=0.02)
