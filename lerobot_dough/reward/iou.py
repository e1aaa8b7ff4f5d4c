"""IoU reward (thesis 4.2.1, Eq. 4.1) and the relative reward of 5.1.3.

``reward = J(dough mask, goal raster)`` in [0, 1]. The image is first scaled to the policy size (128 x 128), as
in the thesis, so that the game's running score and the policies' rewards are the same number.

Empty vs. empty: ``iou`` of two empty masks is defined as 0, not 1. An empty goal only occurs in free mode,
where there is nothing to match and the reward must be 0; and a non-empty goal against an empty dough mask is
0 anyway.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import cv2
import numpy as np
import torch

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


def check_reward_size(size: object) -> int | None:
    """``size`` as an int, or None; a TypeError or ValueError naming the bad value otherwise."""
    if size is None:
        return None
    if isinstance(size, bool) or not isinstance(size, numbers.Integral):
        raise TypeError(
            f"reward image size must be an int (pixels a side) or None (native size), got {size!r} "
            f"({type(size).__name__})"
        )
    if size < 1:
        raise ValueError(f"reward image size must be a positive number of pixels, got {size}")
    return int(size)


def resize_for_reward(image_rgb: np.ndarray, size: int | None = POLICY_IMAGE_SIZE) -> np.ndarray:
    """Scale an image to ``size x size`` (area interpolation; non-uniform for 4:3 images); None keeps it."""
    size = check_reward_size(size)
    image = validate_image(image_rgb)
    if size is None or image.shape[:2] == (size, size):
        return image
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


def relative_reward[ArrayT: (np.ndarray, torch.Tensor)](reward: ArrayT, iou: ArrayT) -> ArrayT:
    """IoU(s_{t+1}) - IoU(s_t) from ``next.reward`` and ``observation.iou`` (first step if it has a time axis)."""
    if iou.ndim == reward.ndim + 1:
        iou = iou[..., 0]
    if isinstance(reward, torch.Tensor):
        return reward - torch.as_tensor(iou, device=reward.device, dtype=reward.dtype)
    return np.asarray(reward) - np.asarray(iou)


def absolute_reward[ArrayT: (np.ndarray, torch.Tensor)](rel_reward: ArrayT, iou: ArrayT) -> ArrayT:
    """Inverse of :func:`relative_reward`: IoU(s_{t+1}) = relative reward + IoU(s_t)."""
    if iou.ndim == rel_reward.ndim + 1:
        iou = iou[..., 0]
    if isinstance(rel_reward, torch.Tensor):
        return rel_reward + torch.as_tensor(iou, device=rel_reward.device, dtype=rel_reward.dtype)
    return np.asarray(rel_reward) + np.asarray(iou)
