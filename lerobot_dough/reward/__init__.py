"""Reward pipeline: dough mask, goal shapes, rasterisation and IoU (thesis 4.2, 4.2.1)."""

from lerobot_dough.reward.goals import (
    GOAL_X_MARGIN,
    draw_goal_line,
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
from lerobot_dough.reward.iou import RewardResult, absolute_reward, compute_reward, iou, relative_reward
from lerobot_dough.reward.mask import MaskConfig, MaskStages, dough_mask, dough_mask_stages

__all__ = [
    "GOAL_X_MARGIN",
    "MaskConfig",
    "MaskStages",
    "RewardResult",
    "absolute_reward",
    "compute_reward",
    "dough_mask",
    "dough_mask_stages",
    "draw_goal_line",
    "goal_area",
    "goal_extent",
    "goal_polyline",
    "iou",
    "make_goal",
    "offset_bounds",
    "random_goal",
    "rasterize_goal",
    "relative_reward",
    "relief_from_mask",
    "resample_goal",
    "validate_goal",
]
