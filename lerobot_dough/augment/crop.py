"""f_crop: random-resize-crop of whole trajectories (thesis 5.2.1, Fig. 5.3).

One set of parameters ``(x0, y0, u)`` is drawn per trajectory and applied to every frame, so the translation
information between frames survives. Geometry, in normalised image coordinates (x right, y down, both in [0, 1]):

* the crop window is ``[x0, x0 + u] x [y0, y0 + u]`` (square, like the policy image) and is resized back to the
  full image with ``torchvision.transforms.v2.functional.resized_crop`` (bilinear, antialiased);
* a point maps as ``x' = (x - x0) / u``, ``y' = (y - y0) / u``. Datasets store *absolute* actions and states, and
  both go through this map, so the relative translation ``a_xy - s_xy`` becomes exactly ``(a_xy - s_xy) / u``
  (the thesis's ``a_xy / u``); ``gamma`` and the opening ``d`` are unchanged, and so are rewards.

Out-of-view policy: with ``keep_in_view=True`` (default) the window is drawn so that it contains every state and
action position of the trajectory; nothing is clamped and the 1/u scaling is exact for every step (trajectories
that span the image get little or no magnification: the lower bound of ``u`` rises accordingly). With
``keep_in_view=False`` the window is unconstrained and mapped positions are clamped to [0, 1]; clamped steps no
longer scale exactly, and the number of clamped coordinates is recorded in the episode's parameters.

Vertical placement and the goal: a goal is a relief *above the constant table row* (``TABLE_ROW_FRACTION``).
``vertical="table"`` (default) puts the window at ``y0 = y_table * (1 - u)``, the one placement that keeps the
table row where it was: the crop magnifies about the table line, so the cropped goal is exact: column ``x'``
takes the height at ``x0 + u x'`` times ``1 / u`` (the crop magnifies vertically too), and rasterising the
cropped goal gives the crop of the rasterised goal (to a pixel). ``vertical="random"`` draws ``y0`` freely; the
table then moves to row ``(y_table - y0) / u`` which a relief vector cannot express, so the cropped goal keeps
the *top edge* of the shape in place (``h' = y_table - (y_table - h - y0) / u``), an approximation documented
in docs/augment.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

import numpy as np
import torch
import torchvision.transforms.v2.functional as TF

from lerobot_dough.augment.episodes import Episode, check_episode
from lerobot_dough.constants import (
    ACTION,
    AUGMENT_PARAMS,
    AUGMENT_PARAMS_DIM,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    SOURCE,
    SOURCE_CODES,
    TABLE_ROW_FRACTION,
)

Vertical = Literal["table", "random"]


@dataclass(frozen=True)
class CropParams:
    """A crop window in pixels of a square ``image_size`` image; ``x0, y0, u`` are its normalised form."""

    left: int
    top: int
    size: int
    image_size: int

    def __post_init__(self) -> None:
        if not (0 < self.size <= self.image_size):
            raise ValueError(f"crop size {self.size} must be in (0, {self.image_size}]")
        if not (
            0 <= self.left <= self.image_size - self.size and 0 <= self.top <= self.image_size - self.size
        ):
            raise ValueError(f"crop window {self} does not lie inside the {self.image_size}px image")

    @property
    def x0(self) -> float:
        return self.left / self.image_size

    @property
    def y0(self) -> float:
        return self.top / self.image_size

    @property
    def u(self) -> float:
        return self.size / self.image_size

    def map_xy(self, xy: np.ndarray) -> np.ndarray:
        """Normalised image points (..., 2) into the cropped image (not clamped)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([(xy[..., 0] - self.x0) / self.u, (xy[..., 1] - self.y0) / self.u], axis=-1)


def _table_step(image_size: int) -> int:
    """Size step that makes ``y_table * (image_size - size)`` a whole number of pixels."""
    return Fraction(TABLE_ROW_FRACTION).limit_denominator(image_size).denominator


def _pixel_span(vmin: float, vmax: float, image_size: int) -> int:
    """Pixels a window with a whole-pixel corner needs to hold the normalised interval [vmin, vmax]."""
    return int(np.ceil(vmax * image_size - 1e-9)) - int(np.floor(vmin * image_size + 1e-9))


def sample_crop_params(
    rng: np.random.Generator,
    image_size: int,
    positions: np.ndarray | None = None,
    scale: tuple[float, float] = (0.5, 1.0),
    vertical: Vertical = "table",
    keep_in_view: bool = True,
) -> CropParams:
    """Draw one crop window; with ``keep_in_view`` it contains every ``positions`` row (normalised x, y)."""
    lo, hi = scale
    if not (0.0 < lo <= hi <= 1.0):
        raise ValueError(f"crop scale range must satisfy 0 < low <= high <= 1, got {scale}")
    if vertical not in ("table", "random"):
        raise ValueError(f"vertical must be 'table' or 'random', got {vertical!r}")
    s = image_size
    yt = TABLE_ROW_FRACTION
    pts = None
    if keep_in_view and positions is not None and len(positions):
        pts = np.clip(np.asarray(positions, dtype=np.float64).reshape(-1, 2), 0.0, 1.0)
        xmin, ymin = pts.min(axis=0)
        xmax, ymax = pts.max(axis=0)
        need = [xmax - xmin]
        if vertical == "table":
            need += [1.0 - ymin / yt if yt > 0 else 1.0, (ymax - yt) / (1.0 - yt) if ymax > yt else 0.0]
        else:
            need += [ymax - ymin]
        lo = max(lo, *need)
        hi = max(hi, lo)
    u = float(rng.uniform(lo, hi)) if hi > lo else lo
    step = _table_step(s) if vertical == "table" else 1
    # round the size *up* to the step so containment survives the quantisation
    size = min(s, int(np.ceil(u * s / step - 1e-9)) * step)
    size = max(size, step)
    if pts is not None:
        # The window's corner is a whole pixel: the span the points cover in whole pixels can be one more than
        # their span times the image size; such a window is grown (the draw of u is kept).
        spans = [_pixel_span(xmin, xmax, s)] + ([_pixel_span(ymin, ymax, s)] if vertical == "random" else [])
        if size < max(spans):
            size = min(s, int(np.ceil(max(spans) / step)) * step)
    if vertical == "table":
        top = round(yt * (s - size))
    if pts is None:
        left = int(rng.integers(0, s - size + 1))
        if vertical == "random":
            top = int(rng.integers(0, s - size + 1))
        return CropParams(left, top, size, s)
    un = size / s

    def window(vmin: float, vmax: float) -> tuple[int, int]:
        first = int(np.ceil(max(0.0, vmax - un) * s - 1e-9))
        last = int(np.floor(min(vmin, 1.0 - un) * s + 1e-9))
        return first, max(first, last)

    a, b = window(xmin, xmax)
    left = int(rng.integers(a, b + 1))
    if vertical == "random":
        a, b = window(ymin, ymax)
        top = int(rng.integers(a, b + 1))
    return CropParams(min(left, s - size), min(top, s - size), size, s)


def crop_images(images: np.ndarray | torch.Tensor, params: CropParams) -> np.ndarray:
    """Crop-and-resize every frame of ``images`` (n, H, W, 3) uint8 with the same window."""
    arr = torch.as_tensor(np.asarray(images))
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.shape[1] != arr.shape[2]:
        raise ValueError(f"images must be (n, S, S, 3), got {tuple(arr.shape)}")
    if arr.shape[1] != params.image_size:
        raise ValueError(f"crop parameters are for {params.image_size}px images, got {arr.shape[1]}px")
    chw = arr.permute(0, 3, 1, 2)
    out = TF.resized_crop(
        chw,
        params.top,
        params.left,
        params.size,
        params.size,
        [params.image_size, params.image_size],
        antialias=True,
    )
    return out.permute(0, 2, 3, 1).contiguous().numpy()


def crop_vectors(vectors: np.ndarray, params: CropParams, clamp: bool = True) -> tuple[np.ndarray, int]:
    """Map the x, y of absolute actions/states (n, 4) through the crop; returns (mapped, clamped count)."""
    arr = np.asarray(vectors, dtype=np.float64).copy()
    arr[:, :2] = params.map_xy(arr[:, :2])
    clamped = 0
    if clamp:
        outside = (arr[:, :2] < 0.0) | (arr[:, :2] > 1.0)
        clamped = int(outside.sum())
        arr[:, :2] = np.clip(arr[:, :2], 0.0, 1.0)
    return arr.astype(np.float32), clamped


def crop_goal(goal: np.ndarray, params: CropParams, vertical: Vertical = "table") -> np.ndarray:
    """The goal relief of the cropped image (see the module docstring for the table-row policy)."""
    g = np.asarray(goal, dtype=np.float64)
    n = g.shape[-1]
    centres = (np.arange(n) + 0.5) / n
    src_x = params.x0 + params.u * centres  # where each new column comes from
    h = np.interp(src_x, centres, g)
    yt = TABLE_ROW_FRACTION
    if vertical == "table":
        out = h / params.u
    else:
        top = (yt - h - params.y0) / params.u
        out = np.where(h > 0, yt - top, 0.0)
    return np.clip(out, 0.0, yt).astype(np.float32)


def augment_params_vector(copy_index: int, source_episode: int, values: list[float]) -> np.ndarray:
    """The ``augment.params`` row: ``[copy, source episode, method-specific...]`` zero-padded."""
    vec = np.zeros(AUGMENT_PARAMS_DIM, dtype=np.float32)
    items = [float(copy_index), float(source_episode), *map(float, values)]
    if len(items) > AUGMENT_PARAMS_DIM:
        raise ValueError(
            f"{len(items)} augmentation parameters do not fit augment.params ({AUGMENT_PARAMS_DIM})"
        )
    vec[: len(items)] = items
    return vec


def crop_episode(
    episode: Episode,
    params: CropParams,
    copy_index: int = 1,
    vertical: Vertical = "table",
    clamp: bool = True,
) -> Episode:
    """f_crop of one trajectory with fixed ``params``; rewards and all other columns are kept."""
    check_episode(episode)
    images = crop_images(episode.images, params)
    states, n_s = crop_vectors(episode.states, params, clamp)
    actions, n_a = crop_vectors(episode.actions, params, clamp)
    goals = np.stack([crop_goal(g, params, vertical) for g in episode.goals])
    frames = dict(episode.frames)
    frames.update({OBS_IMAGE: images, OBS_STATE: states, ACTION: actions, OBS_GOAL: goals})
    n = episode.length
    if AUGMENT_PARAMS in frames:
        vec = augment_params_vector(
            copy_index,
            episode.index,
            [params.x0, params.y0, params.u, n_s + n_a, 0.0 if vertical == "table" else 1.0],
        )
        frames[AUGMENT_PARAMS] = np.repeat(vec[None], n, axis=0)
    if SOURCE in frames:
        frames[SOURCE] = np.full((n, 1), SOURCE_CODES["crop"], dtype=np.int64)
    return Episode(index=episode.index, task=episode.task, frames=frames)


def random_crop_episode(
    episode: Episode,
    rng: np.random.Generator,
    copy_index: int = 1,
    scale: tuple[float, float] = (0.5, 1.0),
    vertical: Vertical = "table",
    keep_in_view: bool = True,
) -> tuple[Episode, CropParams]:
    """Draw parameters for ``episode`` (containing its positions when ``keep_in_view``) and crop it."""
    check_episode(episode)
    positions = np.concatenate([episode.states[:, :2], episode.actions[:, :2]])
    params = sample_crop_params(rng, episode.images.shape[1], positions, scale, vertical, keep_in_view)
    return crop_episode(episode, params, copy_index, vertical, clamp=True), params
