"""IoU reward (thesis 4.2.1, Eq. 4.1) and the relative reward of 5.1.3.

``reward = J(dough mask, goal raster)`` in [0, 1]. The image is first scaled to the policy size (128 x 128), as
in the thesis, so that the game's running score and the policies' rewards are the same number.

Empty vs. empty: ``iou`` of two empty masks is defined as 0, not 1. An empty goal only occurs in free mode,
where there is nothing to match and the reward must be 0; and a non-empty goal against an empty dough mask is
0 anyway.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.reward.goals import rasterize_goal, validate_goal
from lerobot_dough.reward.mask import MaskConfig, dough_mask, validate_image


@dataclass(frozen=True)
class RewardResult:
    """Reward of one image: the IoU and the two masks it compares (at the reward resolution)."""

    iou: float
    mask: np.ndarray  #: bool HxW dough mask
    goal_mask: np.ndarray  #: bool HxW rasterised goal


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of equal shape, in [0, 1] (0 if both are empty)."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"iou needs masks of equal shape, got {a.shape} and {b.shape}")
    if a.dtype != np.bool_ or b.dtype != np.bool_:
        raise ValueError(f"iou needs bool masks, got dtypes {a.dtype} and {b.dtype}")
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return 0.0
    return int(np.count_nonzero(a & b)) / union


def resize_for_reward(image_rgb: np.ndarray, size: int | None = POLICY_IMAGE_SIZE) -> np.ndarray:
    """Scale an image to ``size x size`` (area interpolation; non-uniform for 4:3 images); None keeps it."""
    image = validate_image(image_rgb)
    if size is None or image.shape[:2] == (size, size):
        return image
    if size < 1:
        raise ValueError(f"reward image size must be positive, got {size}")
    interpolation = cv2.INTER_AREA if image.shape[0] >= size and image.shape[1] >= size else cv2.INTER_LINEAR
    return cv2.resize(image, (size, size), interpolation=interpolation)


def compute_reward(
    image_rgb: np.ndarray,
    goal: np.ndarray,
    config: MaskConfig | None = None,
    *,
    size: int | None = POLICY_IMAGE_SIZE,
) -> RewardResult:
    """IoU of the dough in ``image_rgb`` (HxWx3 uint8) with the relief vector ``goal`` (any length).

    The image is resized to ``size x size`` first (``size=None``: native resolution); the goal is resampled to
    the image width and rasterised above the table row.
    """
    goal = validate_goal(goal)
    image = resize_for_reward(image_rgb, size)
    mask = dough_mask(image, config)
    goal_mask = rasterize_goal(goal, image.shape[0], image.shape[1], config)
    return RewardResult(iou=iou(mask, goal_mask), mask=mask, goal_mask=goal_mask)


def relative_reward(iou_next: float, iou_prev: float) -> float:
    """Relative reward of a transition (thesis 5.1.3): the IoU change, in [-1, 1]."""
    for name, value in (("iou_next", iou_next), ("iou_prev", iou_prev)):
        if not (np.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{name} must be an IoU in [0, 1], got {value}")
    return float(iou_next) - float(iou_prev)


def relative_rewards(ious: Sequence[float] | np.ndarray, initial_iou: float) -> np.ndarray:
    """Relative rewards of an episode from its absolute rewards ``IoU(s_1..s_T)`` and ``IoU(s_0)`` (float32)."""
    arr = np.asarray(ious, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"ious must be 1-D, got shape {arr.shape}")
    full = np.concatenate([[initial_iou], arr])
    if not (np.all(np.isfinite(full)) and full.min() >= 0.0 and full.max() <= 1.0):
        raise ValueError("IoU values must lie in [0, 1]")
    return np.diff(full).astype(np.float32)
