"""The five goal shapes (thesis 4.2, Fig. 4.5) as 1-D relief vectors, and their rasterisation.

A goal is a float32 vector with one value per image column: the height of the target shape above the table line
as a fraction of the image height (0 where the column holds no dough). It is independent of the image size:
:func:`resample_goal` maps it to any width, :func:`rasterize_goal` draws it above the constant table row.

The shapes build on each other, in the order of ``constants.GOAL_NAMES`` (docs/tasks.md shows them):

``block``  a rounded rectangular block, the dough's natural start shape.
``dent``   the block with a finger-wide dent pressed into the middle of its top; the displaced dough widens it.
``split``  the dented block cut through at the dent into two halves that sit apart.
``smooth`` the halves merged and flattened into one wide, low slab with a flat top.
``snail``  the slab shaped into a snail seen from the side: a round shell at the left end of a low foot, with a
           small raised head at the right end.

All five enclose about the same area (within 10 % of the block), so that the dough of the default start layout
can fill each one. Profiles are defined on the normalised image x axis, ``u = x - centre``; the centre is
``0.5 + x_offset``.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import cv2
import numpy as np

from lerobot_dough.constants import (
    DISPLAY_IMAGE_HW,
    FREE_MODE_TASK,
    GOAL_LINE_COLORS,
    GOAL_LINE_DASH,
    GOAL_LINE_WIDTH,
    GOAL_NAMES,
    GOAL_WIDTH,
    TABLE_ROW_FRACTION,
)
from lerobot_dough.reward.mask import MaskConfig, reconstruct_mask

#: Shapes keep at least this distance (normalised image width) from the image borders.
GOAL_X_MARGIN: float = 0.08

# Base block (normalised image units): width as a fraction of the image width, height of the image height.
BLOCK_WIDTH: float = 0.26
BLOCK_HEIGHT: float = 0.155


def _superellipse(u: np.ndarray, width: float, height: float, power: float) -> np.ndarray:
    """Upper half of a superellipse: a flat top with rounded shoulders (higher ``power`` = squarer)."""
    t = np.abs(2.0 * u / width)
    inside = t < 1.0
    return np.where(inside, height * np.power(1.0 - np.minimum(t, 1.0) ** power, 1.0 / power), 0.0)


def _block(u: np.ndarray) -> np.ndarray:
    return _superellipse(u, BLOCK_WIDTH, BLOCK_HEIGHT, 6.0)


def _dent(u: np.ndarray) -> np.ndarray:
    # A U-shaped dent half as deep as the block, as wide as a fingertip; the block widens by the lost area.
    width = BLOCK_WIDTH * 1.12
    base = _superellipse(u, width, BLOCK_HEIGHT, 6.0)
    dent = 0.5 * BLOCK_HEIGHT * _superellipse(u, 0.09, 1.0, 2.5)
    return np.maximum(base - dent, 0.0)


def _split(u: np.ndarray) -> np.ndarray:
    # Two halves, each a little narrower than half the dented block, with a clear gap between them.
    half_width = 0.5 * BLOCK_WIDTH
    gap = 0.08
    centre = 0.5 * (half_width + gap)
    left = _superellipse(u + centre, half_width, BLOCK_HEIGHT, 5.0)
    right = _superellipse(u - centre, half_width, BLOCK_HEIGHT, 5.0)
    return np.maximum(left, right)


def _smooth(u: np.ndarray) -> np.ndarray:
    # Wide and low: 1.6 x the block's width at 0.62 x its height, flat on top.
    return _superellipse(u, 1.6 * BLOCK_WIDTH, 0.62 * BLOCK_HEIGHT, 5.0)


def _snail(u: np.ndarray) -> np.ndarray:
    foot = _superellipse(u, 1.8 * BLOCK_WIDTH, 0.28 * BLOCK_HEIGHT, 4.0)
    shell = _superellipse(u + 0.3 * BLOCK_WIDTH, 0.8 * BLOCK_WIDTH, 1.1 * BLOCK_HEIGHT, 2.0)
    head = _superellipse(u - 0.8 * BLOCK_WIDTH, 0.16 * BLOCK_WIDTH, 0.62 * BLOCK_HEIGHT, 2.0)
    return np.maximum.reduce([foot, shell, head])


_PROFILES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "block": _block,
    "dent": _dent,
    "split": _split,
    "smooth": _smooth,
    "snail": _snail,
}
assert tuple(_PROFILES) == GOAL_NAMES, "goal profiles must follow constants.GOAL_NAMES"


def _check_name(name: str) -> None:
    if name != FREE_MODE_TASK and name not in _PROFILES:
        raise ValueError(f"unknown goal {name!r}; expected one of {(*GOAL_NAMES, FREE_MODE_TASK)}")


def _check_width(width: int, what: str = "width") -> int:
    if isinstance(width, bool) or not isinstance(width, int | np.integer) or width < 1:
        raise ValueError(f"{what} must be a positive integer, got {width!r}")
    return int(width)


@cache
def goal_extent(name: str) -> tuple[float, float]:
    """(left, right) end of the shape relative to its centre, in normalised image widths."""
    _check_name(name)
    if name == FREE_MODE_TASK:
        return (0.0, 0.0)
    u = np.linspace(-0.5, 0.5, 20001)
    support = u[_PROFILES[name](u) > 0.0]
    return (float(support[0]), float(support[-1]))


def goal_area(name: str) -> float:
    """Area the shape encloses as a fraction of the image area (the integral of its relief)."""
    _check_name(name)
    if name == FREE_MODE_TASK:
        return 0.0
    u = np.linspace(-0.5, 0.5, 20001)
    return float(np.trapezoid(_PROFILES[name](u), u))


def offset_bounds(name: str) -> tuple[float, float]:
    """Range of x offsets that keep the whole shape ``GOAL_X_MARGIN`` away from the image borders."""
    left, right = goal_extent(name)
    low = GOAL_X_MARGIN - left - 0.5
    high = 0.5 - GOAL_X_MARGIN - right
    return (float(low), float(high))


def make_goal(name: str, width: int = GOAL_WIDTH, x_offset: float = 0.0) -> np.ndarray:
    """The relief vector of goal ``name`` (float32, shape ``(width,)``), centred at ``0.5 + x_offset``.

    ``name == FREE_MODE_TASK`` gives the all-zero vector (free practice: no goal, reward 0).

    Raises:
        ValueError: for an unknown name, a non-positive width, or an offset outside :func:`offset_bounds`.
    """
    _check_name(name)
    width = _check_width(width)
    if not np.isfinite(x_offset):
        raise ValueError(f"x_offset must be finite, got {x_offset}")
    if name == FREE_MODE_TASK:
        return np.zeros(width, dtype=np.float32)
    low, high = offset_bounds(name)
    if not (low - 1e-9 <= x_offset <= high + 1e-9):
        raise ValueError(
            f"x_offset {x_offset} puts goal {name!r} outside the workspace; allowed [{low}, {high}]"
        )
    x = (np.arange(width) + 0.5) / width
    return _PROFILES[name](x - 0.5 - x_offset).astype(np.float32)


def random_goal(name: str, rng: np.random.Generator, width: int = GOAL_WIDTH) -> tuple[np.ndarray, float]:
    """Goal ``name`` at a uniformly random x offset within :func:`offset_bounds`: ``(goal, x_offset)``."""
    _check_name(name)
    if name == FREE_MODE_TASK:
        return make_goal(name, width), 0.0
    low, high = offset_bounds(name)
    x_offset = float(rng.uniform(low, high))
    return make_goal(name, width, x_offset), x_offset


def validate_goal(goal: np.ndarray) -> np.ndarray:
    """Check a relief vector (1-D, finite, values in [0, 1]) and return it as float32."""
    arr = np.asarray(goal)
    if arr.ndim != 1 or arr.shape[0] < 1:
        raise ValueError(f"goal must be a non-empty 1-D relief vector, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"goal must be a real-valued vector, got dtype {arr.dtype}")
    arr = arr.astype(np.float32)
    if not np.all(np.isfinite(arr)):
        raise ValueError("goal contains NaN or infinite values")
    if arr.min() < 0.0 or arr.max() > 1.0:
        raise ValueError(
            f"goal heights must be fractions of the image height in [0, 1], got [{arr.min()}, {arr.max()}]"
        )
    return arr


def resample_goal(goal: np.ndarray, width: int) -> np.ndarray:
    """Resample a relief vector to ``width`` columns (linear interpolation between column centres).

    Heights are fractions of the image height, so they need no rescaling; sampling at column centres makes
    ``resample_goal(make_goal(n, w1), w2)`` agree with ``make_goal(n, w2)`` up to interpolation.
    """
    arr = validate_goal(goal)
    width = _check_width(width)
    n = arr.shape[0]
    if n == width:
        return arr.copy()
    x_old = (np.arange(n) + 0.5) / n
    x_new = (np.arange(width) + 0.5) / width
    return np.interp(x_new, x_old, arr).astype(np.float32)


def table_row(height: int) -> int:
    """Image row of the table surface: goal shapes stand on the rows above it."""
    return round(TABLE_ROW_FRACTION * _check_width(height, "height"))


def rasterize_goal(goal: np.ndarray, height: int, width: int, config: MaskConfig | None = None) -> np.ndarray:
    """Draw a relief vector as a bool ``(height, width)`` mask standing on the table row.

    A pixel is set where its centre lies between the table line and the relief. The raster then passes through
    the same morphological opening as the dough mask (:class:`MaskConfig`), so that it is exactly the mask a
    perfect match would give: a dough whose mask equals the goal raster scores IoU 1. With
    ``config.reconstruct`` the raster's regions that survive the opening are kept whole, as in the dough mask.
    """
    height = _check_width(height, "height")
    relief = resample_goal(goal, width) * height
    base = table_row(height)
    rows = np.arange(height, dtype=np.float32)[:, None] + 0.5  # pixel centres, in pixels from the top
    raster = (rows < base) & (rows >= base - relief[None, :])
    config = config or MaskConfig()
    ky, kx = config.kernel_shape(height, width)
    if (ky > 1 or kx > 1) and raster.any():
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (kx, ky))
        opened = cv2.morphologyEx(
            raster.astype(np.uint8), cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE
        )
        raster = reconstruct_mask(raster, opened) if config.reconstruct else opened > 0
    return raster


def relief_from_mask(mask: np.ndarray) -> np.ndarray:
    """Relief vector of a bool mask: per column, the height of its highest set pixel above the table row.

    The inverse of :func:`rasterize_goal` for shapes without overhangs; useful to turn a captured dough
    state into a goal.
    """
    arr = np.asarray(mask)
    if arr.ndim != 2 or arr.dtype != np.bool_:
        raise ValueError(f"mask must be a 2-D bool array, got shape {arr.shape} and dtype {arr.dtype}")
    height = arr.shape[0]
    base = table_row(height)
    above = arr[:base]
    has = above.any(axis=0)
    top = np.argmax(above, axis=0)  # first set row from the top
    relief = np.where(has, (base - top) / height, 0.0)
    return relief.astype(np.float32)


def goal_polyline(goal: np.ndarray, height: int, width: int) -> np.ndarray:
    """Outline of a goal in pixel coordinates, (N, 2) float32 ``(x, y)``, for drawing the goal line.

    The line runs along the table where the relief is 0, so one polyline traces every part of the shape.
    """
    height = _check_width(height, "height")
    relief = resample_goal(goal, width)
    x = np.arange(width, dtype=np.float32) + 0.5
    y = TABLE_ROW_FRACTION * height - relief * height
    return np.stack([x, y], axis=1).astype(np.float32)


def draw_goal_line(image: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A copy of an RGB ``image`` with the goal line drawn over it, as the game draws it over the camera image.

    Dashes of ``GOAL_LINE_COLORS`` alternate along :func:`goal_polyline`; dash length and width are
    ``GOAL_LINE_DASH`` / ``GOAL_LINE_WIDTH`` at the display width, scaled with the image width. An all-zero goal
    (free practice) has no line, as in the game.
    """
    out = np.ascontiguousarray(image).copy()
    if out.ndim != 3 or out.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got shape {out.shape}")
    if not np.asarray(goal).any():
        return out
    h, w = out.shape[:2]
    scale = w / DISPLAY_IMAGE_HW[1]
    dash = max(2.0, GOAL_LINE_DASH * scale)
    thickness = max(1, round(GOAL_LINE_WIDTH * scale))
    pts = goal_polyline(goal, h, w).astype(np.float64)
    # Resample at unit arc length so that the steep sides of a shape get dashes too, not only its top.
    seg = np.hypot(*np.diff(pts, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1])) + 1))
    dense = np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], axis=1)
    dash_index = (s // dash).astype(int)
    starts = np.flatnonzero(np.diff(dash_index, prepend=-1))
    for k, start in enumerate(starts):
        # Each dash ends where the next begins, so the line has no gaps.
        stop = starts[k + 1] + 1 if k + 1 < len(starts) else len(dense)
        run = np.round(dense[start:stop]).astype(np.int32).reshape(-1, 1, 2)
        color = GOAL_LINE_COLORS[dash_index[start] % len(GOAL_LINE_COLORS)]
        cv2.polylines(out, [run], isClosed=False, color=color, thickness=thickness, lineType=cv2.LINE_AA)
    return out
