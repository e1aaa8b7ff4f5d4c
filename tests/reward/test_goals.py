"""Goal shapes: definition, offsets, resampling, rasterisation above the table row."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_dough.constants import FREE_MODE_TASK, GOAL_NAMES, GOAL_WIDTH, TABLE_ROW_FRACTION
from lerobot_dough.reward.goals import (
    GOAL_X_MARGIN,
    goal_area,
    goal_extent,
    goal_polyline,
    make_goal,
    offset_bounds,
    random_goal,
    rasterize_goal,
    relief_from_mask,
    resample_goal,
    validate_goal,
)
from lerobot_dough.reward.iou import iou
from lerobot_dough.sim.layout import DoughLayout


def _components(mask: np.ndarray) -> int:
    return cv2.connectedComponents(mask.astype(np.uint8))[0] - 1


@pytest.mark.parametrize("name", GOAL_NAMES)
def test_goal_vector_format(name: str) -> None:
    goal = make_goal(name)
    assert goal.shape == (GOAL_WIDTH,) and goal.dtype == np.float32
    assert goal.min() == 0.0 and 0.05 < goal.max() < TABLE_ROW_FRACTION
    # Zero at both ends: the shape lies inside the image with a margin.
    margin = int(GOAL_X_MARGIN * GOAL_WIDTH)
    assert not goal[:margin].any() and not goal[-margin:].any()


def _layout_area(layout: DoughLayout) -> float:
    total = 0.0
    for piece in layout.pieces:
        x, y = piece.points[:, 0], piece.points[:, 1]
        total += 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return total


@pytest.mark.parametrize("name", GOAL_NAMES)
def test_goal_area_matches_the_default_dough(name: str) -> None:
    # Reachable with the dough of the default layout: about the same area (the block slumps a little).
    dough = _layout_area(DoughLayout.default())
    assert goal_area(name) == pytest.approx(goal_area("block"), rel=0.1)
    assert goal_area(name) == pytest.approx(dough, rel=0.15)
    raster_area = rasterize_goal(make_goal(name, 640), 480, 640).mean()
    assert raster_area == pytest.approx(goal_area(name), rel=0.05)


def test_shapes_build_on_each_other_and_differ() -> None:
    rasters = {n: rasterize_goal(make_goal(n), 128, 128) for n in GOAL_NAMES}
    assert {n: _components(r) for n, r in rasters.items()} == {
        "block": 1, "dent": 1, "split": 2, "smooth": 1, "snail": 1
    }  # fmt: skip
    for i, a in enumerate(GOAL_NAMES):
        for b in GOAL_NAMES[i + 1 :]:
            assert iou(rasters[a], rasters[b]) < 0.85, (a, b)
    block, dent, smooth, snail = (make_goal(n) for n in ("block", "dent", "smooth", "snail"))
    mid = slice(GOAL_WIDTH // 2 - 2, GOAL_WIDTH // 2 + 2)
    assert dent[mid].max() < 0.6 * block[mid].min()  # the dent is in the middle
    assert np.count_nonzero(smooth) > 1.4 * np.count_nonzero(block) and smooth.max() < 0.7 * block.max()
    left, right = snail[: GOAL_WIDTH // 2], snail[GOAL_WIDTH // 2 :]
    assert left.max() > block.max() and right.max() < 0.7 * block.max()  # shell left, head right


@pytest.mark.parametrize("name", GOAL_NAMES)
def test_offset_shifts_the_shape(name: str) -> None:
    x = (np.arange(512) + 0.5) / 512
    centred = make_goal(name, 512)
    low, high = offset_bounds(name)
    for offset in (low, 0.5 * high, high):
        shifted = make_goal(name, 512, offset)
        shift = (shifted * x).sum() / shifted.sum() - (centred * x).sum() / centred.sum()
        assert shift == pytest.approx(offset, abs=2 / 512)
        support = np.flatnonzero(shifted)
        assert x[support[0]] >= GOAL_X_MARGIN - 1 / 512 and x[support[-1]] <= 1 - GOAL_X_MARGIN + 1 / 512


def test_offset_bounds_follow_the_extent() -> None:
    for name in GOAL_NAMES:
        left, right = goal_extent(name)
        low, high = offset_bounds(name)
        assert left < 0 < right and low < 0 < high
        assert 0.5 + low + left == pytest.approx(GOAL_X_MARGIN, abs=1e-3)
        assert 0.5 + high + right == pytest.approx(1 - GOAL_X_MARGIN, abs=1e-3)


def test_random_goal_is_reproducible_and_within_bounds() -> None:
    offsets = []
    for seed in range(40):
        goal, offset = random_goal("snail", np.random.default_rng(seed))
        again, offset_again = random_goal("snail", np.random.default_rng(seed))
        np.testing.assert_array_equal(goal, again)
        assert offset == offset_again
        low, high = offset_bounds("snail")
        assert low <= offset <= high
        np.testing.assert_array_equal(goal, make_goal("snail", GOAL_WIDTH, offset))
        offsets.append(offset)
    assert np.std(offsets) > 0.05  # it does move


def test_free_mode_has_no_goal() -> None:
    assert not make_goal(FREE_MODE_TASK, 77).any() and make_goal(FREE_MODE_TASK, 77).shape == (77,)
    goal, offset = random_goal(FREE_MODE_TASK, np.random.default_rng(0))
    assert not goal.any() and offset == 0.0
    assert not rasterize_goal(goal, 96, 128).any()


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: make_goal("circle"), "unknown goal"),
        (lambda: make_goal("block", 0), "positive integer"),
        (lambda: make_goal("block", 128, 0.4), "outside the workspace"),
        (lambda: make_goal("block", 128, float("nan")), "finite"),
        (lambda: resample_goal(np.zeros((2, 3)), 10), "1-D"),
        (lambda: resample_goal(np.array([0.1, np.nan]), 10), "NaN"),
        (lambda: resample_goal(np.array([0.1, -0.2]), 10), r"\[0, 1\]"),
        (lambda: resample_goal(np.array([0.1, 0.2]), 0), "positive integer"),
        (lambda: rasterize_goal(make_goal("block"), 0, 128), "height"),
        (lambda: relief_from_mask(np.zeros((4, 4), np.uint8)), "bool"),
    ],
)
def test_bad_arguments_raise_clear_errors(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("name", GOAL_NAMES)
@pytest.mark.parametrize("width", [64, 160, 640])
def test_resampling_is_consistent(name: str, width: int) -> None:
    goal = make_goal(name, GOAL_WIDTH, 0.05)
    direct = make_goal(name, width, 0.05)
    resampled = resample_goal(goal, width)
    assert resampled.shape == (width,) and resampled.dtype == np.float32
    height = width * 3 // 4
    assert iou(rasterize_goal(resampled, height, width), rasterize_goal(direct, height, width)) > 0.95
    assert np.abs(resampled - direct).mean() < 0.01


def test_resampling_round_trip_is_exact_for_odd_factors() -> None:
    goal = make_goal("dent", GOAL_WIDTH, -0.1)
    np.testing.assert_allclose(
        resample_goal(resample_goal(goal, 5 * GOAL_WIDTH), GOAL_WIDTH), goal, atol=1e-6
    )
    np.testing.assert_array_equal(resample_goal(goal, GOAL_WIDTH), goal)


@settings(max_examples=80, deadline=None)
@given(
    goal=st.integers(1, 200).flatmap(lambda n: arrays(np.float32, n, elements=st.floats(0, 1, width=32))),
    width=st.integers(1, 300),
)
def test_resampling_stays_in_range(goal: np.ndarray, width: int) -> None:
    out = resample_goal(goal, width)
    assert out.shape == (width,)
    assert out.min() >= goal.min() - 1e-6 and out.max() <= goal.max() + 1e-6


@pytest.mark.parametrize("name", GOAL_NAMES)
def test_raster_stands_on_the_table_row(name: str) -> None:
    h, w = 96, 128
    raster = rasterize_goal(make_goal(name, w), h, w)
    rows = np.flatnonzero(raster.any(axis=1))
    assert rows.max() == round(TABLE_ROW_FRACTION * h) - 1
    # The relief read back from the raster is the goal, up to a pixel (the opening trims sharp corners).
    back = relief_from_mask(raster)
    assert np.abs(back - make_goal(name, w)).mean() < 1.0 / h
    assert np.abs(back - make_goal(name, w)).max() < 4.0 / h


def test_rasterize_hand_made_relief() -> None:
    goal = np.zeros(20, np.float32)
    goal[5:12] = 0.25  # 4 rows of a 16-row image
    raster = rasterize_goal(goal, 16, 20)
    expected = np.zeros((16, 20), bool)
    expected[8:12, 5:12] = True  # table row 12
    np.testing.assert_array_equal(raster, expected)


def test_polyline_follows_the_relief() -> None:
    goal = make_goal("block", 640)
    line = goal_polyline(goal, 480, 640)
    assert line.shape == (640, 2)
    np.testing.assert_allclose(line[:, 1], TABLE_ROW_FRACTION * 480 - goal * 480, atol=1e-3)
    assert validate_goal(goal).dtype == np.float32
