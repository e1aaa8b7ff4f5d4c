"""f_crop: trajectory-consistent parameters, exact 1/u rescaling of relative translations, goal consistency."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
import torchvision.transforms.v2.functional as TF
from hypothesis import example, given, settings
from hypothesis import strategies as st
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.crop import (
    CropParams,
    crop_episode,
    crop_goal,
    crop_images,
    random_crop_episode,
    sample_crop_params,
)
from lerobot_dough.augment.episodes import read_episode
from lerobot_dough.constants import (
    AUGMENT_PARAMS,
    GOAL_NAMES,
    REWARD,
    SOURCE,
    SOURCE_CODES,
    TABLE_ROW_FRACTION,
)
from lerobot_dough.reward import make_goal, rasterize_goal


def _toy_episode(toy_root):
    return read_episode(LeRobotDataset("local/toy", root=toy_root), 1)


def test_same_window_on_every_frame(toy_root) -> None:
    ep = _toy_episode(toy_root)
    params = CropParams(left=4, top=6, size=24, image_size=32)
    out = crop_episode(ep, params)
    for i in range(ep.length):  # each frame equals the single-frame crop with the same window
        ref = TF.resized_crop(
            torch.as_tensor(ep.images[i]).permute(2, 0, 1), 6, 4, 24, 24, [32, 32], antialias=True
        )
        np.testing.assert_array_equal(out.images[i], ref.permute(1, 2, 0).numpy())
    rows = out.frames[AUGMENT_PARAMS]
    assert (rows == rows[0]).all() and rows[0][4] == pytest.approx(0.75)
    np.testing.assert_array_equal(out.frames[REWARD], ep.frames[REWARD])  # rewards unchanged
    assert (out.frames[SOURCE] == SOURCE_CODES["crop"]).all()


def test_random_crop_keeps_trajectory_in_view(toy_root) -> None:
    ep = _toy_episode(toy_root)
    for seed in range(20):
        out, p = random_crop_episode(ep, np.random.default_rng(seed))
        for arr in (out.actions, out.states):
            assert arr[:, :2].min() >= 0.0 and arr[:, :2].max() <= 1.0
        assert out.frames[AUGMENT_PARAMS][0][5] == 0  # nothing clamped
        assert p.y0 == pytest.approx(TABLE_ROW_FRACTION * (1 - p.u))  # table row stays put


positions = st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=12).map(
    lambda v: np.array(v, dtype=np.float64)
)


@settings(max_examples=60, deadline=None)
@given(pts=positions, seed=st.integers(0, 2**31 - 1), vertical=st.sampled_from(["table", "random"]))
# A span one pixel longer than its length once its ends meet the pixel grid (the window used to miss it).
@example(pts=np.array([[0.0, 0.89257812], [0.0, 0.06242135]]), seed=1032666, vertical="random")
def test_relative_translation_scales_by_one_over_u(pts: np.ndarray, seed: int, vertical: str) -> None:
    params = sample_crop_params(np.random.default_rng(seed), 128, pts, vertical=vertical)
    mapped = params.map_xy(pts)
    assert mapped.min() >= -1e-9 and mapped.max() <= 1 + 1e-9  # kept in view: no clamping needed
    rel = np.diff(pts, axis=0)
    np.testing.assert_allclose(np.diff(mapped, axis=0), rel / params.u, atol=1e-9)
    assert 0.5 - 1e-9 <= params.u <= 1.0


def test_clamped_mode_records_clamping() -> None:
    params = CropParams(left=64, top=32, size=64, image_size=128)
    from lerobot_dough.augment.crop import crop_vectors

    vec = np.array([[0.1, 0.9, 0.0, 0.5], [0.75, 0.5, 1.0, 0.2]], np.float32)
    out, clamped = crop_vectors(vec, params)
    assert clamped == 2 and out[0, 0] == 0.0 and out[0, 1] == 1.0
    np.testing.assert_allclose(out[1], [0.5, 0.5, 1.0, 0.2])


@pytest.mark.parametrize("name", GOAL_NAMES)
@pytest.mark.parametrize("window", [(0, 64), (20, 100), (37, 76)])
def test_cropped_goal_rasterises_like_the_cropped_raster(name: str, window: tuple[int, int]) -> None:
    left, size = window
    s = 128
    params = CropParams(left=left, top=round(TABLE_ROW_FRACTION * (s - size)), size=size, image_size=s)
    goal = make_goal(name)
    raster = rasterize_goal(goal, s, s)
    img = np.repeat(raster[..., None].astype(np.uint8) * 255, 3, axis=-1)[None]
    cropped_raster = crop_images(img, params)[0, ..., 0] >= 128
    new = rasterize_goal(crop_goal(goal, params), s, s)

    def grow(m: np.ndarray) -> np.ndarray:
        return cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0

    # within a pixel: every pixel of one mask lies within one pixel of the other
    assert not (new & ~grow(cropped_raster)).any()
    assert not (cropped_raster & ~grow(new)).any()
    assert new.sum() == pytest.approx(cropped_raster.sum(), rel=0.05)


def test_bad_crop_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="inside"):
        CropParams(left=100, top=0, size=64, image_size=128)
    with pytest.raises(ValueError, match="scale"):
        sample_crop_params(np.random.default_rng(0), 128, scale=(0.0, 1.0))
