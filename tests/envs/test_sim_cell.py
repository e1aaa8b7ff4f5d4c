"""SimulatedCell: the one stepping loop (render + reward) of the env, the dough_sim robot, the game and collect."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from lerobot_dough.actions import InvalidActionError
from lerobot_dough.constants import DISPLAY_IMAGE_HW, POLICY_IMAGE_SIZE
from lerobot_dough.envs.sim_cell import SimulatedCell
from lerobot_dough.reward import compute_reward, make_goal
from lerobot_dough.sim import CellConfig, DoughCell


def _sim(display: bool = False, noise: float = 0.0, seed: int = 0) -> SimulatedCell:
    cfg = replace(CellConfig.preset("fast"), camera_noise_std=noise)
    return SimulatedCell(DoughCell(cfg.validate(), seed=seed), display=display)


def test_policy_cell_renders_the_policy_image_and_scores_it_against_the_goal() -> None:
    sim = _sim()
    goal = make_goal("block")
    sim.set_goal(goal)
    seen = sim.reset(seed=1)
    assert seen.report is None and not seen.clamped and seen.display is None
    assert seen.image is not None and seen.image.shape == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
    np.testing.assert_array_equal(seen.image, sim.cell.render())  # no camera noise: the same image
    expected = compute_reward(seen.image, goal)
    assert seen.iou == expected.iou and 0.2 < seen.iou <= 1.0  # the default block overlaps the block goal
    np.testing.assert_array_equal(seen.mask, expected.mask)
    np.testing.assert_array_equal(seen.state, sim.cell.gripper_state)
    # Another goal is scored on request; the cell's goal stays.
    far = make_goal("block", x_offset=0.25)
    assert sim.observe(far).iou < seen.iou
    np.testing.assert_array_equal(sim.goal, goal)


def test_step_reports_the_motion_and_what_the_cell_clamped() -> None:
    sim = _sim()
    sim.reset(seed=1)
    inside = sim.step([0.4, 0.5, 1.4, 0.6])  # gamma is rounded, the rest is within the workspace
    assert inside.report is not None and not inside.clamped
    np.testing.assert_allclose(inside.state, [0.4, 0.5, 1.0, 0.6], atol=1e-6)
    below = sim.step({"x": 0.5, "y": 0.99, "gamma": 0, "d": 0.0})  # fingertips below the table
    assert below.clamped and below.report.executed[1] < 0.99
    np.testing.assert_allclose(below.state, below.report.executed, atol=1e-6)
    assert below.iou is None  # no goal, no reward


@pytest.mark.parametrize(
    ("action", "message"),
    [([0.5, float("nan"), 0, 1], "NaN"), ([0.5, 0.5, 0], "4 values"), ([0.5, 0.5, 3, 1], "gamma")],
)
def test_malformed_actions_are_refused_before_the_cell_moves(action, message: str) -> None:
    sim = _sim()
    before = sim.reset(seed=1).state
    with pytest.raises(InvalidActionError, match=message):
        sim.step(action)
    np.testing.assert_array_equal(sim.observe().state, before)


def test_display_cell_derives_the_policy_image_from_the_display_frame() -> None:
    sim = _sim(display=True)
    sim.set_goal(make_goal("dent"))
    seen = sim.reset(seed=2)
    assert seen.display is not None and seen.display.shape == (*DISPLAY_IMAGE_HW, 3)
    resized = cv2.resize(seen.display, (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(seen.image, resized)
    assert seen.iou == compute_reward(seen.display, make_goal("dent")).iou


def test_each_observation_renders_once_so_seeded_camera_noise_is_reproducible() -> None:
    action = [0.45, 0.55, 0, 0.3]
    a, b, c = (_sim(noise=3.0, seed=4) for _ in range(3))
    for sim in (a, b, c):
        sim.reset(seed=5, observe=False)
    stepped = a.step(action).image
    assert b.step(action, observe=False).image is None  # nothing rendered, no noise drawn
    np.testing.assert_array_equal(b.observe().image, stepped)
    c.step(action)
    assert not np.array_equal(c.observe().image, stepped)  # a second render draws new noise


def test_goals_are_validated() -> None:
    sim = _sim()
    with pytest.raises(ValueError, match="goal heights"):
        sim.set_goal(np.full(POLICY_IMAGE_SIZE, 2.0))
    sim.set_goal(None)
    assert sim.goal is None and sim.reset(seed=0).iou is None
