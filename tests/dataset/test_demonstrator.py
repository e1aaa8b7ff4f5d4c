"""The scripted demonstrator: its stopping rule, determinism, and how it plays in the simulator."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_frame, synthetic_goal

from lerobot_dough.constants import REWARD
from lerobot_dough.dataset.demonstrator import (
    LIFT_Y,
    MIN_BAR,
    NEAR_ZERO,
    SAFE_Y,
    PlayerProfile,
    ScriptedDemonstrator,
)
from lerobot_dough.reward import compute_reward, dough_mask, make_goal, offset_bounds


def _profile(**overrides: float) -> PlayerProfile:
    values = dict(
        click_noise=0.005,
        random_action_prob=0.0,
        push_reach=0.05,
        tolerance=0.01,
        press_depth=0.005,
        satisfied_iou=0.7,
        patience=10,
    )
    values.update(overrides)
    return PlayerProfile(**values)


def test_next_goal_when_satisfied() -> None:
    demo = ScriptedDemonstrator(_profile(), np.random.default_rng(0))
    assert not demo.wants_next_goal(0.3)
    assert demo.wants_next_goal(0.71)


def test_patience_ignores_scores_near_zero_and_gives_up_after_it() -> None:
    demo = ScriptedDemonstrator(_profile(patience=4), np.random.default_rng(0))
    # The dough is still on its way to a far goal: no reason to give up, however long it takes.
    assert not any(demo.wants_next_goal(0.0) for _ in range(30))
    assert not demo.wants_next_goal(0.3)  # a new best
    verdicts = [demo.wants_next_goal(0.2) for _ in range(4)]  # worse than the best: lost patience at the 4th
    assert verdicts == [False, False, False, True]
    demo.reset()  # a new goal forgets the old best
    assert not demo.wants_next_goal(0.2)


def test_stuck_player_settles_near_a_fair_best_score() -> None:
    demo = ScriptedDemonstrator(_profile(satisfied_iou=0.75, patience=10), np.random.default_rng(0))
    assert not demo.wants_next_goal(0.68)  # best, 0.07 below what the player hoped for: fair
    assert not any(demo.wants_next_goal(0.55) for _ in range(5))  # stuck, and well below the best
    assert demo.wants_next_goal(0.67)  # stuck for patience // 2 and back near the best: settle


def test_stuck_player_does_not_settle_for_a_poor_best_score() -> None:
    demo = ScriptedDemonstrator(_profile(satisfied_iou=0.8, patience=10), np.random.default_rng(0))
    assert not demo.wants_next_goal(0.4)
    assert not any(demo.wants_next_goal(0.4) for _ in range(9))
    assert demo.wants_next_goal(0.4)  # only patience ends it


def test_bar_drops_with_the_effort_but_not_below_min_bar() -> None:
    demo = ScriptedDemonstrator(
        _profile(satisfied_iou=0.8, bar_decay=0.01, patience=1000), np.random.default_rng(0)
    )
    assert demo.bar == pytest.approx(0.8)
    assert not demo.wants_next_goal(0.1)
    for _ in range(9):  # 10 actions on this goal: the bar is 0.1 lower
        demo.wants_next_goal(0.1)
    assert demo.bar == pytest.approx(0.7)
    assert demo.wants_next_goal(0.71)  # would not have satisfied the player at first
    demo.reset()
    assert demo.bar == pytest.approx(0.8)  # a new goal, fresh hopes
    for _ in range(200):
        demo.wants_next_goal(0.1)
    assert demo.bar == pytest.approx(MIN_BAR)
    assert not demo.wants_next_goal(MIN_BAR - 0.01)
    # A player who hoped for less than MIN_BAR keeps their own bar.
    modest = ScriptedDemonstrator(_profile(satisfied_iou=0.55, bar_decay=0.01), np.random.default_rng(0))
    assert modest.bar == pytest.approx(0.55) and modest.wants_next_goal(0.56)


def _far_block_cell():
    """The fast cell with the block on the right and a block goal at the far left: no overlap."""
    from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout

    cell = DoughCell(CellConfig.preset("fast").validate(), seed=1)
    cell.reset(DoughLayout.rectangle(0.75, 0.27, 0.15), seed=2)
    return cell, make_goal("block", x_offset=offset_bounds("block")[0])


@pytest.mark.timeout(120)
def test_warmup_moves_hover_over_a_new_goal_without_touching_the_dough() -> None:
    cell, goal = _far_block_cell()
    demo = ScriptedDemonstrator(_profile(warmup_moves=3), np.random.default_rng(0))
    image = cell.render()
    mask = dough_mask(image)
    goal_columns = np.flatnonzero(goal > 0.01) / len(goal)
    for _ in range(3):
        planned = demo.next_action(image, goal, cell.gripper_state)
        x, y = float(planned.action[0]), float(planned.action[1])
        assert (
            goal_columns.min() - 0.02 <= x <= goal_columns.max() + 0.02 and SAFE_Y - 0.05 <= y <= SAFE_Y + 0.2
        )
        assert not cell.step(planned.action).contact
        image = cell.render()
        assert compute_reward(image, goal).iou < NEAR_ZERO
    assert np.array_equal(dough_mask(image), mask)  # nothing touched
    demo.wants_next_goal(0.0)
    after = demo.next_action(image, goal, cell.gripper_state)  # warm-up over: the player goes for the dough
    assert after.action[0] > 0.5, after.action


def test_no_warmup_when_the_dough_already_overlaps_the_goal() -> None:
    from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout

    cell = DoughCell(CellConfig.preset("fast").validate(), seed=1)
    cell.reset(DoughLayout.rectangle(0.5, 0.27, 0.15), seed=2)
    goal = make_goal("dent", x_offset=0.05)
    image = cell.render()
    warm = ScriptedDemonstrator(_profile(warmup_moves=5), np.random.default_rng(0))
    cold = ScriptedDemonstrator(_profile(warmup_moves=0), np.random.default_rng(0))
    # Same plan as a player without warm-up (the warm-up consumes no random numbers when skipped).
    a = warm.next_action(image, goal, cell.gripper_state).action
    b = cold.next_action(image, goal, cell.gripper_state).action
    assert np.array_equal(a, b)


def test_collection_goals_favour_the_ends_of_the_offset_range() -> None:
    from lerobot_dough.dataset.collect import collection_goal

    for name in ("block", "snail"):
        low, high = offset_bounds(name)
        draws = [collection_goal(name, np.random.default_rng([7, k])) for k in range(2000)]
        offsets = np.array([o for _, o in draws])
        assert np.all((offsets >= low) & (offsets <= high))
        near_ends = np.mean(np.minimum(offsets - low, high - offsets) < 0.15 * (high - low))
        assert near_ends > 0.5, near_ends  # uniform: 0.3
        goal, offset = draws[0]
        assert np.array_equal(goal, make_goal(name, x_offset=offset))
    again = collection_goal("dent", np.random.default_rng(3))
    assert again[1] == collection_goal("dent", np.random.default_rng(3))[1]


def test_profiles_and_plans_are_deterministic_per_seed() -> None:
    def play(seed: int) -> list[np.ndarray]:
        rng = np.random.default_rng(seed)
        demo = ScriptedDemonstrator(PlayerProfile.sample(rng), rng)
        frames = [synthetic_frame(np.random.default_rng(k)) for k in range(6)]
        state = np.array([0.5, 0.3, 0.0, 1.0], np.float32)
        return [demo.next_action(f, synthetic_goal(k % 5), state).action for k, f in enumerate(frames)]

    a, b, c = play(3), play(3), play(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    for action in a:
        assert action.dtype == np.float32 and action.shape == (4,) and action[2] in (-1.0, 0.0, 1.0)


def test_profiles_vary_between_players() -> None:
    profiles = [PlayerProfile.sample(np.random.default_rng(s)) for s in range(20)]
    satisfied = np.array([p.satisfied_iou for p in profiles])
    # Some players are content with 0.6-0.7, others aim for 0.8 and more (mixed quality).
    assert satisfied.min() < 0.68 and satisfied.max() > 0.8 and np.all((satisfied > 0.6) & (satisfied < 0.9))
    assert len({p.patience for p in profiles}) > 5


@pytest.mark.timeout(120)
def test_far_goal_is_carried_over_from_near_zero_to_a_good_score() -> None:
    """A block goal at the far left, the dough on the right: the player grips the block, carries it over (the
    score stays near 0 until it is put down, like the reset after a goal switch in thesis Fig. 5.2), then
    climbs to what satisfies the player."""
    cell, goal = _far_block_cell()
    demo = ScriptedDemonstrator(_profile(patience=30), np.random.default_rng(0))
    image = cell.render()
    assert compute_reward(image, goal).iou < NEAR_ZERO
    rewards, lifted = [], False
    for _ in range(80):
        planned = demo.next_action(image, goal, cell.gripper_state)
        cell.step(planned.action)
        image = cell.render()
        rewards.append(compute_reward(image, goal).iou)
        # While carried, most of the dough is off the table (particle heights in metres).
        lifted |= bool(np.quantile(cell.particles()[:, 1], 0.1) > 0.01)
        if demo.wants_next_goal(rewards[-1]):
            break
    rewards = np.array(rewards)
    first_reached = int(np.argmax(rewards >= NEAR_ZERO))
    # Above, down, grip, lift, carry, down: at least four actions before the dough lands on the goal.
    assert first_reached >= 4, rewards.round(2)
    assert lifted, rewards.round(2)
    assert rewards[-1] >= 0.7, rewards.round(2)  # satisfied: "Next goal"
    assert len(rewards) < 80


def test_summary_counts_near_zero_rewards_after_goal_switches(tmp_path) -> None:
    """``collection_summary`` on hand-made episodes: which near-0 rewards count as 'right after a switch'."""
    from lerobot_dough.dataset.collect import collection_summary, format_summary
    from lerobot_dough.dataset.loading import load_dough_dataset
    from lerobot_dough.dataset.recorder import DoughRecorder

    rng = np.random.default_rng(0)
    state = np.array([0.5, 0.3, 0.0, 1.0], np.float32)
    episodes = {"block": ([0.0, 0.01, 0.3, 0.02, 0.75], 0.0), "dent": ([0.2, 0.01, 0.65], 0.2)}
    with DoughRecorder.create("local/summary", tmp_path / "ds") as rec:
        for task, (rewards, start) in episodes.items():
            rec.start_episode(task, synthetic_goal(0), "scripted", initial_iou=start)
            ious = [start, *rewards[:-1]]
            for reward, iou in zip(rewards, ious, strict=True):
                rec.add_transition(synthetic_frame(rng), state, state, reward=reward, iou_before=iou)
            rec.end_episode(synthetic_frame(rng), state, rewards[-1])
    summary = collection_summary(load_dough_dataset("local/summary", root=tmp_path / "ds"))
    assert summary["episodes"] == 2 and summary["transitions"] == 8
    # near 0: block 0.0, 0.01, 0.02 and dent 0.01; before the dough reached the goal: only block's first two.
    assert summary["reward_near_zero_share"] == pytest.approx(4 / 8)
    assert summary["near_zero_after_switch_share"] == pytest.approx(2 / 8)
    assert summary["final_iou_hist"]["counts"] == [0, 0, 0, 0, 0, 0, 1, 1, 0, 0]
    assert summary["final_iou_share_0.6_0.85"] == 1.0 and summary["final_iou_mean"] == pytest.approx(0.7)
    assert summary["final_iou_mean_by_goal"] == pytest.approx({"block": 0.75, "dent": 0.65})
    assert "block 0.750, dent 0.650" in format_summary(summary)


@pytest.mark.timeout(300)
def test_small_collection_looks_like_human_data(tmp_path) -> None:
    """Two far goals in a row (seed 17: the block goal appears at the far left of the fresh dough, the dent far to
    the right of it): both episodes start with rewards near 0 (warm-up moves over the new goal, then the way
    over) and end with a score the player accepts. The same holds for the other far-start seeds 13, 35, 37,
    40, 52 and 67 (near-0 share 0.12-0.58, finals 0.57-0.76)."""
    import json

    from lerobot_dough.dataset.collect import SUMMARY_FILE, CollectConfig, collect, collection_summary
    from lerobot_dough.dataset.loading import load_dough_dataset

    root = tmp_path / "ds"
    cfg = CollectConfig(
        repo_id="local/human_like", root=str(root), goals=("block", "dent"), max_steps=60, workers=1, seed=17
    )
    collect(cfg)
    summary = collection_summary(load_dough_dataset("local/human_like", root=root))
    assert json.loads((root / SUMMARY_FILE).read_text()) == summary
    assert summary["episodes"] == 2
    assert summary["near_zero_after_switch_share"] >= 0.1, summary
    # Every near-0 reward is on the way to the goal (warm-up, pushes or a carry over), none after the score
    # first passed 0.3: the zeros come from the goal switch, not from a player who wrecks the dough.
    ds = load_dough_dataset("local/human_like", root=root)
    cols = ds.hf_dataset.select_columns([REWARD, "episode_index"]).with_format("numpy")[:]
    reward, episode = np.asarray(cols[REWARD]).reshape(-1), np.asarray(cols["episode_index"]).reshape(-1)
    for e in np.unique(episode):
        r = reward[episode == e]
        assert np.flatnonzero(r < 0.05).max() < np.flatnonzero(r >= 0.3).min(), np.round(r, 2)
    assert summary["final_iou_share_0.6_0.85"] >= 0.5, summary
    assert summary["final_iou_mean"] >= 0.6, summary


@pytest.mark.timeout(120)
def test_raise_squeezes_a_wide_slab_up_into_the_snail_shell() -> None:
    """A slab wider than the open gripper under a snail goal: the player squeezes the dough around the shell
    (both fingers come down beside it and close to its width), which raises the dough there and the score while
    the fingers hold it. (Here the raised shell slumps again once the open fingers are lifted away.)"""
    from lerobot_dough.dataset.demonstrator import OPENING_WIDTH, Scene
    from lerobot_dough.reward import relief_from_mask, resample_goal
    from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout

    cell = DoughCell(CellConfig.preset("fast").validate(), seed=1)
    cell.reset(DoughLayout.rectangle(0.5, 0.47, 0.07), seed=2)
    goal = make_goal("snail")
    demo = ScriptedDemonstrator(_profile(click_noise=0.0), np.random.default_rng(0))
    image = cell.render()
    relief = relief_from_mask(dough_mask(image))
    scene = Scene(relief, resample_goal(goal, len(relief)))
    # the shell's columns at half its height (the head, at the other end, is not part of it)
    top = int(np.argmax(scene.goal))
    high = scene.goal >= 0.5 * scene.goal[top]
    lo, hi = top, top
    while high[lo - 1]:
        lo -= 1
    while high[hi + 1]:
        hi += 1
    shell = np.arange(lo, hi + 1)
    plan = demo._squeeze(scene)
    assert plan is not None and len(plan) == 5
    grip = plan[2].action  # come down open, close on the dough
    assert abs(grip[0] - scene.x(shell.mean())) < 0.02  # centred on the shell, not on the whole slab
    assert grip[3] * OPENING_WIDTH == pytest.approx(len(shell) / scene.width, abs=0.02)
    assert plan[1].action[3] > grip[3] and plan[2].keyframe
    iou0, height0 = compute_reward(image, goal).iou, relief[shell].max()
    for planned in plan[:3]:  # above, down open, close
        cell.step(planned.action)
    image = cell.render()
    assert relief_from_mask(dough_mask(image))[shell].max() > height0 + 0.02
    assert compute_reward(image, goal).iou > iou0 + 0.05


@pytest.mark.parametrize("shortcuts", [False, True])
def test_shortcut_player_comes_straight_down_from_place_r_start(shortcuts: bool) -> None:
    """From Place R's start the gripper hangs right over the block: a player with ``shortcuts`` comes straight
    down to grip it, the others lift to the travel height first; both carry the block onto the goal."""
    from lerobot_dough.envs.tasks import EVAL_TASKS
    from lerobot_dough.sim import CellConfig, DoughCell

    task = EVAL_TASKS["place_r"]
    cell = DoughCell(CellConfig.preset("fast").validate(), seed=1)
    cell.reset(task.layout, seed=2, gripper=task.gripper)
    goal = task.goal()
    demo = ScriptedDemonstrator(_profile(shortcuts=shortcuts), np.random.default_rng(0))
    image = cell.render()
    start_y = float(cell.gripper_state[1])
    first = demo.next_action(image, goal, cell.gripper_state).action
    if shortcuts:
        assert first[1] > start_y + 0.2, first  # down to the block's foot
    else:
        assert first[1] == pytest.approx(SAFE_Y, abs=0.03), first
    cell.step(first)
    for _ in range(task.horizon - 1):
        image = cell.render()
        if demo.wants_next_goal(compute_reward(image, goal).iou):
            break
        cell.step(demo.next_action(image, goal, cell.gripper_state).action)
    assert compute_reward(cell.render(), goal).iou > 0.5


@pytest.mark.parametrize("hops", [1, 2])
def test_a_two_move_carry_stops_on_the_way_and_still_places_the_block(hops: int) -> None:
    """Place R's block, lifted, goes to the goal in one move or stops once in between (``carry_hops``)."""
    from lerobot_dough.envs.tasks import EVAL_TASKS
    from lerobot_dough.sim import CellConfig, DoughCell

    task = EVAL_TASKS["place_r"]
    cell = DoughCell(CellConfig.preset("fast").validate(), seed=1)
    cell.reset(task.layout, seed=2, gripper=task.gripper)
    goal = task.goal()
    demo = ScriptedDemonstrator(_profile(carry_hops=hops), np.random.default_rng(0))
    lifted_xs = []  # gripper x of each action that moves the lifted, closed gripper sideways
    for _ in range(task.horizon):
        image = cell.render()
        if demo.wants_next_goal(compute_reward(image, goal).iou):
            break
        before = cell.gripper_state.copy()
        action = demo.next_action(image, goal, before).action
        lifted = abs(action[1] - LIFT_Y) < 0.03 and abs(before[1] - LIFT_Y) < 0.03
        if lifted and abs(action[0] - before[0]) > 0.02:
            lifted_xs.append(float(action[0]))
        cell.step(action)
    assert len(lifted_xs) == hops, lifted_xs
    start_x = float(task.gripper[0])
    if hops == 2:
        first, last = lifted_xs
        share = (first - start_x) / (last - start_x)
        assert 0.2 < share < 0.8, (start_x, lifted_xs)  # a stop on the way, not at either end
    assert compute_reward(cell.render(), goal).iou > 0.5
