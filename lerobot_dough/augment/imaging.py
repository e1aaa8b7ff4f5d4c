"""Conversions between dataset images (uint8 HWC) and model tensors (float CHW in [-1, 1]) and back, and the
batch image operations around the models: resizing, kept detail, mirroring, paired crops, dough masks."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from lerobot_dough.constants import GAMMA_INDEX
from lerobot_dough.reward import dough_mask


def to_model(
    images: np.ndarray | torch.Tensor, size: int, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """(n, H, W, 3) uint8 -> (n, 3, size, size) float32 in [-1, 1] (antialiased resize when sizes differ)."""
    arr = torch.as_tensor(np.asarray(images) if not isinstance(images, torch.Tensor) else images)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"expected (n, H, W, 3) images, got shape {tuple(arr.shape)}")
    x = arr.to(device).permute(0, 3, 1, 2).float() / 127.5 - 1.0
    if x.shape[-2:] != (size, size):
        x = resize_input(x, size)
    return x.contiguous()


def resize_input(x: torch.Tensor, size: int) -> torch.Tensor:
    """(n, 3, h, w) -> (n, 3, size, size) the way dataset images reach the models (antialiased bilinear)."""
    return F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)


def resize_output(x: torch.Tensor, size: int) -> torch.Tensor:
    """(n, 3, h, w) -> (n, 3, size, size) the way predictions reach the dataset (see :func:`to_uint8`)."""
    shrink = size < max(x.shape[-2:])
    return F.interpolate(x, size=(size, size), mode="bicubic", antialias=shrink, align_corners=False)


def carry_detail(full: torch.Tensor, small: torch.Tensor, pred: torch.Tensor, tol: float) -> torch.Tensor:
    """A model-resolution prediction ``pred`` of ``small`` (= ``full`` shrunk by :func:`resize_input`) at
    ``full``'s resolution, keeping ``full``'s fine detail wherever the prediction leaves the pixel unchanged.

    Enlarging alone blurs every edge of the scene at every step; here a pixel that ``pred`` changes by less
    than ``tol`` (on each channel, in [-1, 1] units) is ``full`` plus that small change, and only the pixels
    the model does change (moved dough, the gripper) come from the enlarged prediction.
    """
    size = full.shape[-1]
    if small.shape[-1] == size:
        return pred
    up_pred, up_small = resize_output(pred, size), resize_output(small, size)
    still = (up_pred - up_small).abs().amax(dim=1, keepdim=True) < tol
    return torch.where(still, full + (up_pred - up_small), up_pred).clamp(-1.0, 1.0)


def to_uint8(x: torch.Tensor, size: int | None = None) -> np.ndarray:
    """(n, 3, h, w) in [-1, 1] -> (n, size, size, 3) uint8 (bicubic resize when ``size`` differs).

    Bicubic, not bilinear: the dough's edge stays sharper, so its colour-thresholded mask grows less (held-out
    128 px sim states sent through 64 px and back keep a mask IoU of 0.953 with the original, bilinear 0.941).
    Antialiasing only when shrinking: torch's antialiased bicubic kernel is softer when enlarging (0.948).
    """
    x = x.detach().float()
    if size is not None and x.shape[-2:] != (size, size):
        x = resize_output(x, size)
    x = ((x.clamp(-1.0, 1.0) + 1.0) * 127.5).round().to(torch.uint8)
    return x.permute(0, 2, 3, 1).cpu().numpy()


def random_resized_crop_batch(
    images: list[torch.Tensor], scale: tuple[float, float], generator: torch.Generator | None = None
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """The same random square crop (resized back) for each row of every tensor in ``images``.

    Returns the cropped tensors and (B, 3) parameters ``(x0, y0, u)`` in normalised coordinates, so callers map
    positions with ``x' = (x - x0) / u``. Batched with ``affine_grid``: one crop per sample, no Python loop.
    """
    b = images[0].shape[0]
    device = images[0].device
    lo, hi = scale
    u = lo + (hi - lo) * torch.rand(b, generator=generator).to(device)
    x0 = (1.0 - u) * torch.rand(b, generator=generator).to(device)
    y0 = (1.0 - u) * torch.rand(b, generator=generator).to(device)
    theta = torch.zeros(b, 2, 3, device=device)
    theta[:, 0, 0] = u
    theta[:, 1, 1] = u
    # output pixel at normalised [-1, 1] coordinate p samples input at u * p + (2 * x0 + u - 1)
    theta[:, 0, 2] = 2.0 * x0 + u - 1.0
    theta[:, 1, 2] = 2.0 * y0 + u - 1.0
    out = []
    for img in images:
        grid = F.affine_grid(theta.to(img.dtype), list(img.shape), align_corners=False)
        out.append(F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=False))
    return out, torch.stack([x0, y0, u], dim=1)


def mirror_batch(
    frames: torch.Tensor, vectors: list[torch.Tensor], flip: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Left-right mirror of the samples where ``flip`` (B,) is true: images (B, ..., 3, h, w) flipped along
    their width, and each ``<x, y, gamma, d>`` vector (B, ..., 4) mapped with ``x -> 1 - x`` (x is the
    normalised image column) and ``gamma -> -gamma`` (a turn about the vertical tool axis mirrors to the
    opposite turn). A symmetry of a mirror-symmetric cell such as the simulator's, whose gravity, table and
    tools prefer no side (tests/sim); only a one-sided key light is mirrored with the scene.
    """
    if not bool(flip.any()):
        return frames, vectors
    sel = flip.view(-1, *([1] * (frames.ndim - 1)))
    frames = torch.where(sel, frames.flip(-1), frames)
    out = []
    for vec in vectors:
        mirrored = vec.clone()
        mirrored[..., 0] = 1.0 - vec[..., 0]
        mirrored[..., GAMMA_INDEX] = -vec[..., GAMMA_INDEX]
        out.append(torch.where(flip.view(-1, *([1] * (vec.ndim - 1))), mirrored, vec))
    return frames, out


def dough_masks(images: torch.Tensor, dilate: int = 0) -> torch.Tensor:
    """(B, 1, h, w) float {0, 1} dough masks of model images (the reward pipeline's ``dough_mask``).

    ``dilate`` > 0 grows each mask by that many pixels (max-pooling), e.g. to cover the blurred rim of a
    predicted dough or the pixels a moving dough leaves.
    """
    masks = np.stack([dough_mask(img) for img in to_uint8(images)]).astype(np.float32)
    m = torch.from_numpy(masks)[:, None].to(images.device)
    if dilate > 0:
        m = F.max_pool2d(m, kernel_size=2 * dilate + 1, stride=1, padding=dilate)
    return m
