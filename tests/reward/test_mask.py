"""Dough mask: input validation, hand-made images, photo-like scenes, and robustness on arbitrary images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lerobot_dough.constants import DOUGH_HSV_HIGH, DOUGH_HSV_LOW, POLICY_IMAGE_SIZE
from lerobot_dough.reward.iou import iou, resize_for_reward
from lerobot_dough.reward.mask import MaskConfig, dough_mask, dough_mask_stages

BLUE = (35, 60, 170)
GREEN = (70, 170, 60)


def _canvas(h: int = 128, w: int = 128) -> np.ndarray:
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BLUE
    img[int(0.75 * h) :] = (225, 225, 230)  # foil
    return img


def test_config_defaults_come_from_constants() -> None:
    cfg = MaskConfig()
    assert cfg.hsv_low == DOUGH_HSV_LOW and cfg.hsv_high == DOUGH_HSV_HIGH
    assert cfg.kernel_shape(128, 128) == (3, 3)
    assert cfg.kernel_shape(480, 640) == (11, 15)
    assert cfg.kernel_shape(8, 8) == (1, 1)
    assert MaskConfig(morph_kernel_fraction=0.0).kernel_shape(480, 640) == (1, 1)
    assert cfg.min_area(128, 128) == 20
    assert cfg.min_area(480, 640) == round(20 * 480 * 640 / 128**2)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hsv_low": (90, 0, 0), "hsv_high": (40, 255, 255)}, "channel H"),
        ({"hsv_high": (35, 255, 300)}, "channel V"),
        ({"hsv_low": (1, 2)}, "3 entries"),
        ({"morph_kernel_fraction": -0.1}, "morph_kernel_fraction"),
        ({"min_region_area_fraction": 1.5}, "min_region_area_fraction"),
    ],
)
def test_config_rejects_bad_thresholds(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MaskConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reconstruct": "no"}, "MaskConfig.reconstruct must be True or False, got 'no'"),
        ({"reconstruct": 0}, "MaskConfig.reconstruct must be True or False, got 0"),
        ({"morph_kernel_fraction": "0.1"}, "MaskConfig.morph_kernel_fraction must be a number in"),
        ({"min_region_area_fraction": None}, "MaskConfig.min_region_area_fraction must be a number in"),
        ({"hsv_low": (35.5, 60, 30)}, r"MaskConfig.hsv_low must be 3 ints \(H, S, V\)"),
    ],
)
def test_config_names_values_of_the_wrong_type(kwargs: dict, match: str) -> None:
    with pytest.raises(TypeError, match=match):
        MaskConfig(**kwargs)


@pytest.mark.parametrize("hw", [(1, 1), (2, 40), (40, 2)])
def test_images_smaller_than_the_opening_kernel_are_named(hw: tuple[int, int]) -> None:
    image = np.zeros((*hw, 3), np.uint8)
    image[:] = GREEN
    with pytest.raises(
        ValueError,
        match=f"image_rgb is {hw[0]}x{hw[1]} px, smaller than the dough mask's 3 px opening kernel",
    ):
        dough_mask(image)
    # Without the opening the mask is defined: the threshold with the area filter.
    assert dough_mask(image, MaskConfig(morph_kernel_fraction=0.0)).all()
    # At the kernel's own size the mask is computed.
    assert dough_mask(np.full((3, 40, 3), GREEN, np.uint8)).all()


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((8, 8), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((8, 8, 4), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((0, 8, 3), np.uint8), "empty"),
        (np.zeros((8, 8, 3), np.float32), "uint8"),
        ([[[0, 0, 0]]], "numpy array"),
    ],
)
def test_rejects_bad_images(image: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dough_mask(image)  # type: ignore[arg-type]


def test_rectangle_is_segmented_exactly() -> None:
    img = _canvas()
    img[70:96, 40:80] = GREEN
    mask = dough_mask(img)
    expected = np.zeros((128, 128), bool)
    expected[70:96, 40:80] = True
    assert mask.dtype == np.bool_ and mask.shape == (128, 128)
    np.testing.assert_array_equal(mask, expected)


def test_specks_and_small_regions_are_dropped_large_ones_kept() -> None:
    img = _canvas()
    img[70:96, 20:50] = GREEN  # dough
    img[60:84, 90:110] = GREEN  # second piece
    img[10:14, 10:14] = GREEN  # 16 px: survives the opening, fails the area threshold
    rng = np.random.default_rng(0)
    ys, xs = rng.integers(0, 60, 40), rng.integers(60, 128, 40)
    img[ys, xs] = GREEN  # single-pixel noise: removed by the opening
    stages = dough_mask_stages(img)
    assert stages.threshold[10, 10] and stages.opened[10, 10] and not stages.mask[10, 10]
    assert stages.threshold[ys, xs].all() and not stages.opened[ys, xs].any()
    # Each stage only removes pixels.
    assert not (stages.opened & ~stages.threshold).any()
    assert not (stages.mask & ~stages.opened).any()
    n_labels, _ = cv2.connectedComponents(stages.mask.astype(np.uint8))
    assert n_labels - 1 == 2
    assert stages.mask[70:96, 20:50].all() and stages.mask[60:84, 90:110].all()


def test_dough_touching_the_border_is_kept() -> None:
    img = _canvas()
    img[70:96, 0:30] = GREEN
    assert dough_mask(img)[70:96, 0:30].all()


def test_grey_gripper_white_foil_and_blue_shades_are_not_dough() -> None:
    img = _canvas()
    for i, v in enumerate(np.linspace(10, 255, 12).astype(int)):  # curtain from deep shadow to highlight
        img[:96, i * 10 : i * 10 + 10] = (int(v * 0.25), int(v * 0.45), v)
    img[0:80, 60:70] = (140, 140, 145)  # finger
    img[100:104, 20:40] = 255  # specular glint on foil
    assert not dough_mask(img).any()


def test_mask_scales_with_resolution() -> None:
    small = _canvas(120, 160)
    small[60:90, 50:100] = GREEN
    large = cv2.resize(small, (640, 480), interpolation=cv2.INTER_NEAREST)
    down = cv2.resize(dough_mask(large).astype(np.uint8), (160, 120), interpolation=cv2.INTER_NEAREST) > 0
    assert iou(down, dough_mask(small)) > 0.98


def test_photo_like_scenes_segment_well(photo_factory) -> None:
    scores = []
    for seed in range(12):
        photo = photo_factory(seed)
        image = resize_for_reward(photo.image)
        truth = cv2.resize(
            photo.truth.astype(np.uint8) * 255, (POLICY_IMAGE_SIZE,) * 2, interpolation=cv2.INTER_AREA
        )
        scores.append(iou(dough_mask(image), truth > 127))
    scores = np.array(scores)
    assert scores.mean() > 0.95, scores
    assert scores.min() > 0.8, scores


def test_photo_like_scenes_without_dough_give_an_empty_mask(photo_factory) -> None:
    for seed in range(6):
        photo = photo_factory(1000 + seed, with_dough=False)
        assert not photo.truth.any()
        assert dough_mask(resize_for_reward(photo.image)).sum() == 0
        assert dough_mask(photo.image).sum() == 0


def test_photo_like_scene_at_native_resolution(photo_factory) -> None:
    photo = photo_factory(7, height=720, width=960)
    assert iou(dough_mask(photo.image), photo.truth) > 0.9


images = st.tuples(st.integers(3, 48), st.integers(3, 48)).flatmap(
    lambda hw: arrays(np.uint8, (hw[0], hw[1], 3), elements=st.integers(0, 255))
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(image=images)
def test_mask_never_crashes_on_arbitrary_images(image: np.ndarray) -> None:
    stages = dough_mask_stages(image)
    assert stages.mask.shape == image.shape[:2] and stages.mask.dtype == np.bool_
    assert not (stages.mask & ~stages.threshold).any()


@settings(max_examples=60, deadline=None)
@given(
    image=images,
    low=st.tuples(st.integers(0, 179), st.integers(0, 255), st.integers(0, 255)),
    kernel=st.floats(0.0, 0.2),
    area=st.floats(0.0, 0.5),
)
def test_mask_never_crashes_with_any_valid_config(
    image: np.ndarray, low: tuple[int, int, int], kernel: float, area: float
) -> None:
    cfg = MaskConfig(
        hsv_low=low, hsv_high=(179, 255, 255), morph_kernel_fraction=kernel, min_region_area_fraction=area
    )
    side = cfg.kernel_shape(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)[0]
    if min(image.shape[:2]) < side:
        with pytest.raises(ValueError, match=f"smaller than the dough mask's {side} px opening kernel"):
            dough_mask(image, cfg)
    else:
        assert dough_mask(image, cfg).shape == image.shape[:2]
