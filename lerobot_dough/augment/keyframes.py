"""The keyframe evaluation set (thesis 5.3): keyframes plus random-resize-cropped copies of each.

Keyframes are frames whose action is semantically clear (a dent, a cut, a grip), flagged by the scripted
demonstrator in the ``keyframe`` column (``dataset.splits.keyframe_indices``). :func:`keyframe_set` stacks them
with ``n_crops`` cropped copies each, for measuring a policy's action error under pixel shifts. The crops are
f_crop's (``augment.crop``): a square window ``(x0, y0, u)`` resized back to the full image, the action's and
state's x, y mapped as ``(x - x0) / u``, ``(y - y0) / u`` (not clamped, so the labels stay exact) and the goal
relief cropped with ``crop_goal``.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.crop import (
    CropParams,
    Vertical,
    crop_goal,
    crop_images,
    crop_vectors,
    sample_crop_params,
)
from lerobot_dough.constants import ACTION, OBS_GOAL, OBS_IMAGE, OBS_IOU, OBS_STATE, REWARD
from lerobot_dough.dataset.splits import SPLITS_FILE, keyframe_indices, load_splits


def _crop_image(image: torch.Tensor, params: CropParams) -> torch.Tensor:
    """A (3, S, S) float image through :func:`crop_images` (which takes frames last-axis-channels)."""
    out = crop_images(image.permute(1, 2, 0)[None], params)[0]
    return torch.from_numpy(out).permute(2, 0, 1).to(image.dtype)


def _crop_vector(vec: torch.Tensor, params: CropParams) -> torch.Tensor:
    mapped, _ = crop_vectors(vec.numpy()[None], params, clamp=False)
    return torch.from_numpy(mapped[0]).to(vec.dtype)


def keyframe_set(
    ds: LeRobotDataset,
    n_crops: int = 4,
    seed: int = 0,
    episodes: list[int] | None = None,
    scale: tuple[float, float] = (0.9, 1.0),
    vertical: Vertical = "random",
) -> dict[str, torch.Tensor]:
    """Keyframes and ``n_crops`` random-resize-cropped copies of each, as stacked tensors.

    ``scale`` bounds the crop's side as a fraction of the image's; ``vertical`` is f_crop's placement (``random``:
    anywhere; ``table``: about the table row, where the cropped goal is exact). Keys: ``observation.image``
    (N, 3, H, W) float in [0, 1], ``observation.state``, ``observation.goal``, ``action`` (absolute, in the
    crop's coordinates), ``observation.iou``, ``next.reward``, ``crop`` (N, 4) normalised ``(top, left, height,
    width)`` (``(0, 0, 1, 1)`` for the originals), ``is_crop`` (N,) bool and ``index`` (N,) the source row.
    ``episodes=None`` uses the test split if ``meta/dough_splits.json`` exists. The crops are drawn from a
    generator seeded by ``seed``, so the set does not depend on (or change) the global random state.
    """
    if n_crops < 0:
        raise ValueError(f"n_crops must be >= 0, got {n_crops}")
    if episodes is None and (Path(ds.root) / SPLITS_FILE).exists():
        episodes = load_splits(ds.root)["test"]
    rows = keyframe_indices(ds, episodes)
    if not rows:
        raise ValueError("the dataset has no keyframes in the selected episodes (keyframe column all False)")
    rng = np.random.default_rng(seed)
    out: dict[str, list[torch.Tensor]] = defaultdict(list)
    for row in rows:
        item = ds[row]
        img = item[OBS_IMAGE]
        size = img.shape[-1]
        if img.shape[-2] != size:
            raise ValueError(f"keyframe_set crops square images, got {tuple(img.shape[-2:])} at row {row}")
        for k in range(n_crops + 1):
            if k == 0:
                out[OBS_IMAGE].append(img)
                out[OBS_STATE].append(item[OBS_STATE])
                out[ACTION].append(item[ACTION])
                out[OBS_GOAL].append(item[OBS_GOAL])
                out["crop"].append(torch.tensor([0.0, 0.0, 1.0, 1.0]))
            else:
                params = sample_crop_params(rng, size, None, scale, vertical, keep_in_view=False)
                out[OBS_IMAGE].append(_crop_image(img, params))
                out[OBS_STATE].append(_crop_vector(item[OBS_STATE], params))
                out[ACTION].append(_crop_vector(item[ACTION], params))
                goal = crop_goal(item[OBS_GOAL].numpy(), params, vertical)
                out[OBS_GOAL].append(torch.from_numpy(goal).to(item[OBS_GOAL].dtype))
                out["crop"].append(torch.tensor([params.y0, params.x0, params.u, params.u]))
            out[OBS_IOU].append(item[OBS_IOU].reshape(()))
            out[REWARD].append(item[REWARD].reshape(()))
            out["is_crop"].append(torch.tensor(k > 0))
            out["index"].append(torch.tensor(row))
    return {key: torch.stack(values) for key, values in out.items()}
