"""Dough segmentation of a camera image (thesis 4.2.1, Fig. 4.6).

HSV colour threshold -> morphological opening (erosion then dilation) -> connected components -> regions below
an area threshold are dropped. With ``MaskConfig(reconstruct=True)`` (off by default: the thesis's pipeline,
which the datasets' rewards were computed with) the opening only decides *which* threshold regions are dough:
every connected region of the threshold image that keeps at least one pixel through the opening is kept whole
(a morphological reconstruction of the opened image inside the threshold image), so dough parts thinner than
the kernel, such as a strand left by a cut, survive while isolated specks still vanish (docs/tasks.md, "Thin
dough parts"). The same code serves the simulator's renderings and real photos of green dough in front of the
blue curtain; all thresholds live in :mod:`lerobot_dough.constants` so that both agree.
Kernel size and minimum area are fractions of the image size, so the mask of a resized image matches the
resized mask.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import cv2
import numpy as np

from lerobot_dough.constants import (
    DOUGH_HSV_HIGH,
    DOUGH_HSV_LOW,
    MASK_RECONSTRUCT,
    MIN_REGION_AREA_FRACTION,
    MORPH_KERNEL_FRACTION,
    POLICY_IMAGE_SIZE,
)


@dataclass(frozen=True)
class MaskConfig:
    """Thresholds of the dough mask (OpenCV HSV: H in [0, 180), S and V in [0, 256))."""

    hsv_low: tuple[int, int, int] = DOUGH_HSV_LOW
    hsv_high: tuple[int, int, int] = DOUGH_HSV_HIGH
    #: Side of the opening kernel as a fraction of the image side (per axis, rounded to an odd pixel count).
    morph_kernel_fraction: float = MORPH_KERNEL_FRACTION
    #: Connected regions with fewer pixels than this fraction of the image area are dropped.
    min_region_area_fraction: float = MIN_REGION_AREA_FRACTION
    #: Keep every threshold region that survives the opening whole, thin parts included (a reconstruction by
    #: dilation of the opened image inside the threshold image); False is the thesis's pipeline. The goal raster
    #: gets the same treatment (:func:`lerobot_dough.reward.goals.rasterize_goal`). See docs/tasks.md.
    reconstruct: bool = MASK_RECONSTRUCT

    def __post_init__(self) -> None:
        for name in ("hsv_low", "hsv_high"):
            value = getattr(self, name)
            if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 3:
                raise ValueError(f"MaskConfig.{name} must have 3 entries (H, S, V), got {value!r}")
            if not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in value):
                raise TypeError(f"MaskConfig.{name} must be 3 ints (H, S, V), got {value!r}")
        for name in ("morph_kernel_fraction", "min_region_area_fraction"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"MaskConfig.{name} must be a number in [0, 1), got {value!r}")
        if not isinstance(self.reconstruct, bool | np.bool_):
            raise TypeError(f"MaskConfig.reconstruct must be True or False, got {self.reconstruct!r}")
        limits = (179, 255, 255)
        for i, (lo, hi, top) in enumerate(zip(self.hsv_low, self.hsv_high, limits, strict=True)):
            if not (0 <= lo <= hi <= top):
                raise ValueError(
                    f"MaskConfig HSV channel {'HSV'[i]}: need 0 <= low <= high <= {top}, got low={lo}, high={hi}"
                )
        if not (0.0 <= self.morph_kernel_fraction < 1.0):
            raise ValueError(
                f"MaskConfig.morph_kernel_fraction must be in [0, 1), got {self.morph_kernel_fraction}"
            )
        if not (0.0 <= self.min_region_area_fraction < 1.0):
            raise ValueError(
                f"MaskConfig.min_region_area_fraction must be in [0, 1), got {self.min_region_area_fraction}"
            )

    def kernel_shape(self, height: int, width: int) -> tuple[int, int]:
        """Opening kernel (rows, columns) for a ``height x width`` image.

        Each side scales with its own image axis, because a 4:3 display image and the square policy image show
        the same field of view. Sizes are rounded to the nearest odd count: an even kernel has no centre and
        shifts the mask by a pixel. (1, 1) means no opening: with the default fraction that is every axis under
        86 px (the 64 px world-model images, say), where only the area threshold drops specks.
        """
        if self.morph_kernel_fraction == 0.0:
            return (1, 1)
        ref = self.morph_kernel_fraction * POLICY_IMAGE_SIZE  # kernel side at the policy resolution

        def odd(n: int) -> int:
            return 2 * max(0, round((ref * n / POLICY_IMAGE_SIZE - 1) / 2)) + 1

        return (odd(height), odd(width))

    def min_area(self, height: int, width: int) -> int:
        """Smallest kept region in pixels for an image of ``height x width``."""
        return round(self.min_region_area_fraction * height * width)


@dataclass(frozen=True)
class MaskStages:
    """The intermediate images of Fig. 4.6, for figures and debugging."""

    threshold: np.ndarray  #: (b) bool HxW, HSV threshold
    opened: np.ndarray  #: (c) bool HxW, after erosion + dilation
    #: (c) int32 HxW, connected-component labels (0 = background) of ``opened``, or with ``reconstruct`` of the
    #: threshold image, 0 also on the threshold regions that did not survive the opening
    labels: np.ndarray
    mask: np.ndarray  #: (d) bool HxW, regions that pass the area threshold


def validate_image(image_rgb: np.ndarray, name: str = "image_rgb") -> np.ndarray:
    """Check that ``image_rgb`` is an HxWx3 uint8 array and return it C-contiguous."""
    if not isinstance(image_rgb, np.ndarray):
        raise ValueError(f"{name} must be a numpy array (HxWx3 uint8), got {type(image_rgb).__name__}")
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
        raise ValueError(f"{name} must have shape (H, W, 3), got {image_rgb.shape}")
    if image_rgb.shape[0] < 1 or image_rgb.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {image_rgb.shape}")
    if image_rgb.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8 RGB in [0, 255], got dtype {image_rgb.dtype}")
    return np.ascontiguousarray(image_rgb)


def open_mask(binary: np.ndarray, config: MaskConfig) -> np.ndarray:
    """Morphological opening of a uint8 0/255 image with the config's kernel for its size (a copy-free no-op
    for a (1, 1) kernel)."""
    ky, kx = config.kernel_shape(*binary.shape[:2])
    if ky == 1 and kx == 1:
        return binary
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (kx, ky))
    # BORDER_CONSTANT 0 for erosion would eat dough touching the frame; replicate keeps it.
    return cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE)


def _touched_components(binary: np.ndarray, opened: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Components of ``binary`` (8-connected): labels, which of them hold a pixel of ``opened``, their areas."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8, ltype=cv2.CV_32S)
    keep = np.zeros(n, dtype=bool)
    keep[labels[opened > 0]] = True
    keep[0] = False
    return labels, keep, stats[:, cv2.CC_STAT_AREA]


def reconstruct_mask(binary: np.ndarray, opened: np.ndarray) -> np.ndarray:
    """Bool mask of the 8-connected regions of ``binary`` that hold at least one pixel of ``opened``.

    This is the morphological reconstruction by dilation of ``opened`` under ``binary`` (``opened`` lies inside
    ``binary``), computed with one connected-components pass instead of iterated geodesic dilations.
    """
    labels, keep, _ = _touched_components(np.asarray(binary, dtype=np.uint8), np.asarray(opened))
    return keep[labels]


def dough_mask_stages(image_rgb: np.ndarray, config: MaskConfig | None = None) -> MaskStages:
    """Run the masking pipeline and return every stage (see :func:`dough_mask`)."""
    config = config or MaskConfig()
    image = validate_image(image_rgb)
    height, width = image.shape[:2]
    kernel = config.kernel_shape(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)[0]
    if kernel > 1 and min(height, width) < kernel:
        raise ValueError(
            f"image_rgb is {height}x{width} px, smaller than the dough mask's {kernel} px opening kernel "
            f"(MaskConfig.morph_kernel_fraction={config.morph_kernel_fraction:g} of the {POLICY_IMAGE_SIZE} px "
            f"policy image): pass an image of at least {kernel} px a side, or morph_kernel_fraction=0"
        )
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    threshold = cv2.inRange(hsv, np.array(config.hsv_low, np.uint8), np.array(config.hsv_high, np.uint8))
    opened = open_mask(threshold, config)
    min_area = max(config.min_area(height, width), 1)
    if config.reconstruct:
        labels, keep, area = _touched_components(threshold, opened)
        keep &= area >= min_area
        labels = np.where(keep[labels], labels, 0).astype(np.int32)
    else:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8, ltype=cv2.CV_32S)
        keep = np.zeros(n, dtype=bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    mask = keep[labels]
    return MaskStages(threshold=threshold > 0, opened=opened > 0, labels=labels, mask=mask)


def dough_mask(image_rgb: np.ndarray, config: MaskConfig | None = None) -> np.ndarray:
    """Boolean HxW mask of the dough in an RGB ``uint8`` image of any size.

    Raises:
        ValueError: if the image is not an HxWx3 ``uint8`` array, or a side is shorter than the opening kernel.
    """
    return dough_mask_stages(image_rgb, config).mask
