"""What the planners maximise: the IoU reward of a predicted or simulated outcome image against the goal.

The score of an image is its IoU reward (``reward.compute_reward``, the same pipeline as the env's) minus a tie
breaker: ``TIE_BREAK`` times the distance between the centroids of the dough mask and the goal raster. The IoU
is exactly 0 for every outcome whose dough misses the goal (the two place tasks start that way), and a ranking
of equal scores would leave the search blind there; the centroid distance tells it which outcomes brought the
dough closer. At 1e-3 per image width it can only reorder outcomes whose IoUs differ by less than about 1e-3.
"""

from __future__ import annotations

import numpy as np

from lerobot_dough.reward import compute_reward

#: Weight of the mask-to-goal centroid distance (normalised image units) subtracted from the IoU.
TIE_BREAK: float = 1e-3


def _centroid(mask: np.ndarray) -> np.ndarray | None:
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return None
    return np.array([cols.mean() / mask.shape[1], rows.mean() / mask.shape[0]])


def outcome_score(image: np.ndarray, goal: np.ndarray) -> float:
    """IoU reward of ``image`` (H, W, 3) uint8 against ``goal``, with the centroid tie breaker."""
    result = compute_reward(image, goal)
    a, b = _centroid(result.mask), _centroid(result.goal_mask)
    distance = float(np.linalg.norm(a - b)) if a is not None and b is not None else 1.0
    return result.iou - TIE_BREAK * distance


def outcome_scores(images: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """:func:`outcome_score` of each image of an (n, H, W, 3) batch."""
    return np.array([outcome_score(img, goal) for img in images], dtype=np.float64)
