"""Side-view camera rendering of the cell: blue curtain, foil-covered table, shaded green dough, grey fingertips.

The scene is drawn at the display resolution; the policy image is that picture resized (INTER_AREA), so both
show the same field of view. Dough colours stay well inside ``DOUGH_HSV_LOW/HIGH`` and everything else well
outside, so the reward's HSV segmentation (thesis 4.2.1) works on simulated images as on real photos.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lerobot_dough.constants import DISPLAY_IMAGE_HW, DOUGH_HSV_HIGH, DOUGH_HSV_LOW
from lerobot_dough.sim.config import DOUGH_PORE_CLOSING, DOUGH_SMOOTHING, CellConfig
from lerobot_dough.sim.geometry import finger_boxes

# OpenCV HSV (H in [0, 180)). Safe margins to the segmentation thresholds, asserted by the tests.
_DOUGH_HUE = 60.0
_DOUGH_SAT = 175.0
_DOUGH_VAL = 165.0
_CURTAIN_HSV = (112.0, 170.0, 150.0)
_FOIL_RGB = (196, 198, 204)
_FINGER_RGB = (150, 150, 152)
_PALM_RGB = (96, 96, 100)


@dataclass(frozen=True)
class Appearance:
    """Scene appearance, fixed per episode (seeded at reset when randomisation is on)."""

    dough_hue: float = _DOUGH_HUE
    dough_sat: float = _DOUGH_SAT
    curtain_hue: float = _CURTAIN_HSV[0]
    gain: float = 1.0  # global brightness
    light_angle: float = -0.6  # direction of the key light (radians from vertical, negative = from the left)
    fold_phase: float = 0.0  # curtain folds

    @classmethod
    def sample(cls, cfg: CellConfig, rng: np.random.Generator) -> Appearance:
        """Seeded randomisation of colours and lighting within ranges that keep the HSV segmentation valid."""
        kw: dict[str, float] = {"fold_phase": float(rng.uniform(0, 2 * np.pi))}
        if cfg.randomize_colors:
            kw |= {
                "dough_hue": float(rng.uniform(52, 68)),
                "dough_sat": float(rng.uniform(140, 210)),
                "curtain_hue": float(rng.uniform(104, 120)),
            }
        if cfg.randomize_lighting:
            kw |= {"gain": float(rng.uniform(0.85, 1.12)), "light_angle": float(rng.uniform(-1.0, 1.0))}
        return cls(**kw)


def _to_u8(a: np.ndarray, high: float) -> np.ndarray:
    """Round half to even and clip into [0, high] as uint8 (np.rint semantics, without float64 temporaries)."""
    a = np.broadcast_to(np.asarray(a, dtype=np.float32), np.shape(a))
    return np.clip(np.rint(a), 0, high).astype(np.uint8)


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    shape = np.broadcast_shapes(np.shape(h), np.shape(s), np.shape(v))
    chans = [
        np.ascontiguousarray(np.broadcast_to(_to_u8(c, hi), shape))
        for c, hi in ((h, 179), (s, 255), (v, 255))
    ]
    return cv2.cvtColor(cv2.merge(chans), cv2.COLOR_HSV2RGB)


class Renderer:
    """Draws cell states at the display resolution. One instance per config (it caches the background)."""

    def __init__(self, cfg: CellConfig, spacing: float) -> None:
        self.cfg = cfg
        self.hw = DISPLAY_IMAGE_HW
        self.spacing = spacing
        self._bg_cache: dict[Appearance, np.ndarray] = {}
        h, w = self.hw
        self.table_px = round(cfg.table_row_fraction * h)
        self.px_per_m = np.array([w / cfg.fov_width, h / cfg.fov_height])
        s_px = spacing * self.px_per_m[0]
        #: Display-pixel area of one particle's share of the dough (the sampling cell, spacing^2).
        self.particle_px_area = float(spacing * spacing * self.px_per_m[0] * self.px_per_m[1])
        self._blur_sigma = max(0.8, DOUGH_SMOOTHING * s_px)
        close = max(3, round(DOUGH_PORE_CLOSING * s_px) | 1)
        self._close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close, close))

    # --- geometry -----------------------------------------------------------------------------------------
    def to_pixels(self, pts: np.ndarray) -> np.ndarray:
        """World (y, z) metres -> display pixel (col, row) floats."""
        col = pts[..., 0] * self.px_per_m[0]
        row = self.cfg.table_row_fraction * self.hw[0] - pts[..., 1] * self.px_per_m[1]
        return np.stack([col, row], axis=-1)

    def dough_mask(self, particles: np.ndarray) -> np.ndarray:
        """Occupancy of the dough at the display resolution (bool HxW), from the particle positions.

        The outline is the half level of the smoothed material density: every particle adds its share of the
        dough's area (one sampling cell) at its pixel, a Gaussian spreads it, and pixels where the density
        reaches 0.5 are dough. Inside the dough the density is about 1, and at a straight edge it falls to 0.5
        half a particle spacing beyond the last particles, where the material ends; torn, sparse or thin dough
        shows with the area its particles hold; a closing fills pores narrower than ``DOUGH_PORE_CLOSING``
        particle spacings. (Drawing a disc per particle and closing the gaps, as before, added a rim to every
        outline and widened every crumb and strand: worked dough showed up to 40 % larger than its particles'
        det F area.)
        """
        h, w = self.hw
        mask = np.zeros((h, w), dtype=bool)
        if len(particles) == 0:
            return mask
        px = self.to_pixels(particles)
        cols = np.clip(np.floor(px[:, 0]).astype(np.int64), 0, w - 1)
        rows = np.clip(np.floor(px[:, 1]).astype(np.int64), 0, h - 1)
        pad = 4 * int(np.ceil(self._blur_sigma)) + 2
        r0, r1 = max(0, rows.min() - pad), min(h, rows.max() + pad + 1)
        c0, c1 = max(0, cols.min() - pad), min(w, cols.max() + pad + 1)
        roi_w = c1 - c0
        # particles sharing a pixel add up (bincount: a scatter-add without a Python loop)
        counts = np.bincount((rows - r0) * roi_w + (cols - c0), minlength=(r1 - r0) * roi_w)
        density = counts.astype(np.float32) * np.float32(self.particle_px_area)
        density = cv2.GaussianBlur(density.reshape(r1 - r0, roi_w), (0, 0), self._blur_sigma)
        # pores narrower than the closing (gaps in the particle sampling, not in the dough) are filled
        inside = cv2.morphologyEx((density >= 0.5).view(np.uint8), cv2.MORPH_CLOSE, self._close)
        mask[r0:r1, c0:c1] = inside.view(bool)
        # nothing of the dough is visible below the table surface
        mask[self.table_px :] = False
        return mask

    def gripper_mask(self, pose: np.ndarray) -> np.ndarray:
        """Pixels the gripper (fingertips, palm, shaft) covers at the display resolution (bool HxW).

        :meth:`draw` paints the gripper over the dough, so the dough the camera sees is
        ``dough_mask(particles) & ~gripper_mask(pose)``: the ground truth a segmentation of the image is scored
        against.
        """
        canvas = np.zeros((*self.hw, 3), dtype=np.uint8)
        self._draw_gripper(canvas, pose, Appearance())  # every gripper colour is non-zero
        return canvas.any(axis=2)

    # --- drawing ----------------------------------------------------------------------------------------------
    def background(self, app: Appearance) -> np.ndarray:
        if app not in self._bg_cache:
            self._bg_cache.clear()
            h, w = self.hw
            cols = np.arange(w, dtype=np.float64)
            rows = np.arange(h, dtype=np.float64)[:, None]
            folds = (
                0.86
                + 0.1 * np.sin(cols / w * 2 * np.pi * 5.3 + app.fold_phase)
                + 0.04 * np.sin(cols / w * 2 * np.pi * 13.1 + 2 * app.fold_phase)
            )
            vignette = 1.0 - 0.12 * (rows / h)
            val = _CURTAIN_HSV[2] * folds[None, :] * vignette * app.gain
            img = _hsv_to_rgb(np.full((h, w), app.curtain_hue), np.full((h, w), _CURTAIN_HSV[1]), val)
            t = self.table_px
            depth = np.linspace(0.0, 1.0, h - t)[:, None, None]
            foil = np.array(_FOIL_RGB, dtype=np.float64) * (0.9 + 0.1 * depth) * app.gain
            img[t:] = np.clip(foil, 0, 255).astype(np.uint8)
            img[t : t + 2] = (np.array(_FOIL_RGB) * 0.7 * app.gain).clip(0, 255).astype(np.uint8)
            self._bg_cache[app] = img
        return self._bg_cache[app].copy()

    def draw(
        self,
        particles: np.ndarray,
        pose: np.ndarray,
        app: Appearance,
        noise_rng: np.random.Generator | None,
    ) -> np.ndarray:
        """The display image (H, W, 3) uint8 RGB of dough particles (M, 2) and the gripper pose (y, z, theta, gap)."""
        img = self.background(app)
        mask = self.dough_mask(particles)
        if mask.any():
            self._shade_dough(img, mask, app)
        self._draw_gripper(img, pose, app)
        if noise_rng is not None and self.cfg.camera_noise_std > 0:
            noise = noise_rng.normal(0.0, self.cfg.camera_noise_std, size=img.shape)
            img = np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)
        return img

    def _shade_dough(self, img: np.ndarray, mask: np.ndarray, app: Appearance) -> None:
        # bounding box from row / column projections (much cheaper than np.nonzero of the full mask)
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(axis=0))
        pad = 3
        r0, r1 = max(0, rows[0] - pad), min(mask.shape[0], rows[-1] + pad + 1)
        c0, c1 = max(0, cols[0] - pad), min(mask.shape[1], cols[-1] + pad + 1)
        m = mask[r0:r1, c0:c1].astype(np.uint8)
        # a bulged height field from the distance to the outline gives soft, plausible shading
        dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)
        height = np.sqrt(dist)
        gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3)
        gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3)
        lx, ly = np.float32(np.sin(app.light_angle)), np.float32(-np.cos(app.light_angle))  # light from above
        norm = np.sqrt(gx * gx + gy * gy + np.float32(4.0))
        lambert = (-gx * lx - gy * ly + np.float32(2.0)) / norm
        shade = np.clip(np.float32(0.62) + np.float32(0.38) * lambert, np.float32(0.6), np.float32(1.05))
        val = shade * np.float32(_DOUGH_VAL * app.gain)
        sat = np.float32(app.dough_sat) * (np.float32(1.0) - np.float32(0.08) * (shade - np.float32(0.8)))
        rgb = _hsv_to_rgb(np.float32(app.dough_hue), sat, val)
        np.copyto(img[r0:r1, c0:c1], rgb, where=m.astype(bool)[:, :, None])

    def _draw_gripper(self, img: np.ndarray, pose: np.ndarray, app: Appearance) -> None:
        boxes = finger_boxes(self.cfg, np.asarray(pose, dtype=np.float64))
        finger = tuple(int(min(255, c * app.gain)) for c in _FINGER_RGB)
        edge = tuple(int(c * 0.7) for c in finger)
        palm = tuple(int(min(255, c * app.gain)) for c in _PALM_RGB)
        tops, spans = [], []
        for cy, cz, hw, hh in boxes:
            (c0, r0), (c1, r1) = self.to_pixels(np.array([[cy - hw, cz + hh], [cy + hw, cz - hh]]))
            p0, p1 = (round(c0), round(r0)), (round(c1) - 1, round(r1) - 1)
            cv2.rectangle(img, p0, p1, finger, thickness=-1)
            cv2.rectangle(img, p0, p1, edge, thickness=1)
            tops.append(p0[1])
            spans += [p0[0], p1[0]]
        # the gripper's palm above the fingertips (visual only: it is never low enough to touch the dough)
        top = min(tops)
        palm_h = max(4, round(0.02 * self.px_per_m[1]))
        cv2.rectangle(img, (min(spans) - 3, top - palm_h), (max(spans) + 3, top - 1), palm, thickness=-1)
        shaft_w = max(3, round(0.012 * self.px_per_m[0]))
        mid = (min(spans) + max(spans)) // 2
        cv2.rectangle(img, (mid - shaft_w, 0), (mid + shaft_w, top - palm_h), palm, thickness=-1)


def resize_image(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """The display picture resized to another resolution (area averaging, like the real camera pipeline)."""
    if (height, width) == img.shape[:2]:
        return img
    interp = cv2.INTER_AREA if height <= img.shape[0] and width <= img.shape[1] else cv2.INTER_LINEAR
    return cv2.resize(img, (width, height), interpolation=interp)


def hsv_in_dough_range(rgb: np.ndarray) -> np.ndarray:
    """Boolean mask of pixels inside the dough's HSV range (the reward's first step), for tests and checks."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, np.array(DOUGH_HSV_LOW), np.array(DOUGH_HSV_HIGH)).astype(bool)
