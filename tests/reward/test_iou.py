"""IoU reward: the measure itself, the full image pipeline, and relative rewards."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_dough.constants import DISPLAY_IMAGE_HW, FREE_MODE_TASK, GOAL_NAMES, POLICY_IMAGE_SIZE
from lerobot_dough.reward.goals import make_goal, rasterize_goal
from lerobot_dough.reward.iou import absolute_reward, compute_reward, iou, relative_reward

BLUE = np.array([35, 60, 170], np.uint8)
FOIL = np.array([225, 225, 230], np.uint8)
GREEN = np.array([70, 170, 60], np.uint8)


def _scene(mask: np.ndarray) -> np.ndarray:
    """A picture with dough exactly where ``mask`` is set (curtain above the table, foil below)."""
    h, w = mask.shape
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BLUE
    img[round(0.75 * h) :] = FOIL
    img[mask] = GREEN
    return img


def test_iou_hand_made() -> None:
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[0:2, 0:2] = True
    b[0:2, 1:3] = True
    assert iou(a, b) == pytest.approx(2 / 6)
    assert iou(a, a) == 1.0
    assert iou(a, ~a) == 0.0
    assert iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 0.0  # documented: empty vs empty
    with pytest.raises(ValueError, match="equal shape"):
        iou(a, np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="bool"):
        iou(a.astype(np.uint8), b)


masks = st.tuples(st.integers(1, 24), st.integers(1, 24)).flatmap(
    lambda hw: st.tuples(arrays(np.bool_, hw), arrays(np.bool_, hw))
)


@settings(max_examples=150, deadline=None)
@given(pair=masks)
def test_iou_properties(pair: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = pair
    value = iou(a, b)
    assert 0.0 <= value <= 1.0
    assert value == iou(b, a)
    if a.any():
        assert iou(a, a) == 1.0
    if value == 1.0:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", GOAL_NAMES)
@pytest.mark.parametrize("hw", [(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE), DISPLAY_IMAGE_HW, (90, 200)])
def test_dough_equal_to_the_goal_raster_scores_one(name: str, hw: tuple[int, int]) -> None:
    h, w = hw
    goal = make_goal(name, 128, 0.1)
    image = _scene(rasterize_goal(goal, h, w))
    result = compute_reward(image, goal, size=None)
    assert result.iou == 1.0
    np.testing.assert_array_equal(result.mask, result.goal_mask)
    # The same picture scored at the policy resolution (what the game and the dataset use) is close to 1;
    # upscaling a tiny image blurs too much to ask the same of it.
    assert compute_reward(image, goal).iou > (0.95 if min(hw) >= POLICY_IMAGE_SIZE else 0.8)


def test_reward_hand_made_half_overlap() -> None:
    goal = np.zeros(128, np.float32)
    goal[32:64] = 24 / 128  # a 32 x 24 px block standing on row 96
    dough = np.zeros((128, 128), bool)
    dough[72:96, 48:80] = True  # the same block shifted right by half its width
    result = compute_reward(_scene(dough), goal)
    assert result.iou == pytest.approx(16 / 48)
    assert result.mask.sum() == 32 * 24 and result.goal_mask.sum() == 32 * 24


def test_reward_is_computed_at_policy_size_by_default() -> None:
    goal = make_goal("block")
    image = _scene(rasterize_goal(goal, *DISPLAY_IMAGE_HW))
    result = compute_reward(image, goal)
    assert result.mask.shape == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
    assert compute_reward(image, goal, size=None).mask.shape == DISPLAY_IMAGE_HW


def test_no_dough_and_free_mode_give_zero() -> None:
    empty = _scene(np.zeros((128, 128), bool))
    assert compute_reward(empty, make_goal("block")).iou == 0.0
    full = _scene(rasterize_goal(make_goal("block"), 128, 128))
    assert compute_reward(full, make_goal(FREE_MODE_TASK)).iou == 0.0


def test_reward_rises_as_dough_approaches_the_goal() -> None:
    goal = make_goal("block")
    raster = rasterize_goal(goal, 128, 128)
    scores = [compute_reward(_scene(np.roll(raster, s, axis=1)), goal).iou for s in (40, 20, 10, 0)]
    assert scores == sorted(scores) and scores[-1] == 1.0 and scores[0] < 0.2


def test_reward_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="uint8"):
        compute_reward(np.zeros((8, 8, 3), np.float64), make_goal("block"))
    with pytest.raises(ValueError, match="NaN"):
        compute_reward(np.zeros((8, 8, 3), np.uint8), np.full(128, np.nan))


@pytest.mark.parametrize("size", [True, 1.5, 128.0, "128", (128, 128), np.float32(64)])
def test_reward_size_of_the_wrong_type_is_named(size: object) -> None:
    image, goal = np.zeros((8, 8, 3), np.uint8), make_goal("block")
    with pytest.raises(TypeError, match=r"reward image size must be an int \(pixels a side\) or None.*got"):
        compute_reward(image, goal, size=size)  # type: ignore[arg-type]


@pytest.mark.parametrize("size", [0, -128])
def test_reward_size_out_of_range_is_named(size: int) -> None:
    with pytest.raises(
        ValueError, match=f"reward image size must be a positive number of pixels, got {size}"
    ):
        compute_reward(np.zeros((8, 8, 3), np.uint8), make_goal("block"), size=size)


def test_reward_size_takes_numpy_ints_and_a_too_small_size_is_named() -> None:
    goal = make_goal("block")
    image = _scene(rasterize_goal(goal, 128, 128))
    assert compute_reward(image, goal, size=np.int64(64)).mask.shape == (64, 64)
    with pytest.raises(ValueError, match="2x2 px, smaller than the dough mask's 3 px opening kernel"):
        compute_reward(image, goal, size=2)


@settings(max_examples=60, deadline=None)
@given(
    image=st.tuples(st.integers(3, 40), st.integers(3, 40)).flatmap(
        lambda hw: arrays(np.uint8, (hw[0], hw[1], 3), elements=st.integers(0, 255))
    ),
    goal=st.integers(1, 64).flatmap(lambda n: arrays(np.float32, n, elements=st.floats(0, 1, width=32))),
    size=st.sampled_from([None, 32, 128]),
)
def test_reward_never_crashes_and_stays_in_unit_interval(image: np.ndarray, goal: np.ndarray, size) -> None:
    result = compute_reward(image, goal, size=size)
    assert 0.0 <= result.iou <= 1.0
    assert result.mask.shape == result.goal_mask.shape


def test_relative_reward_inverse_and_terminal_zero() -> None:
    reward = np.array([0.3, 0.5, 0.5], dtype=np.float32)
    iou = np.array([0.1, 0.3, 0.5], dtype=np.float32)
    rel = relative_reward(reward, iou)
    np.testing.assert_allclose(rel, [0.2, 0.2, 0.0], atol=1e-7)
    np.testing.assert_allclose(absolute_reward(rel, iou), reward, atol=1e-7)
    rel_t = relative_reward(torch.from_numpy(reward), torch.from_numpy(np.stack([iou, reward], -1)))
    np.testing.assert_allclose(rel_t.numpy(), rel, atol=1e-7)


def test_reward_of_resized_scene_matches_resized_masks() -> None:
    goal = make_goal("split", 128, -0.1)
    image = cv2.resize(_scene(rasterize_goal(goal, 128, 128)), (640, 480), interpolation=cv2.INTER_NEAREST)
    assert compute_reward(image, goal).iou > 0.97
