"""Synthetic "photo-like" images of the real cell: green dough before a folded blue curtain, foil, gripper."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest


@dataclass
class Photo:
    image: np.ndarray  #: HxWx3 uint8 RGB
    truth: np.ndarray  #: bool HxW, visible dough


def _smooth_noise(rng: np.random.Generator, h: int, w: int, scale: int) -> np.ndarray:
    small = rng.normal(size=(max(2, h // scale), max(2, w // scale))).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def make_photo(
    seed: int, height: int = 480, width: int = 640, with_dough: bool = True, with_gripper: bool = True
) -> Photo:
    """One random photo-like scene with its ground-truth dough mask.

    What makes it hard: curtain folds from deep shadow to bright highlights with a cyan or purple cast, a
    lighting gradient and vignette, white foil with specular glints and blue reflections, a shaded dough with a
    dark underside, its cast shadow, grey fingertips occluding it, sensor noise and JPEG compression.
    """
    rng = np.random.default_rng(seed)
    h, w = height, width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xn, yn = xx / w, yy / h
    table = int(h * rng.uniform(0.68, 0.8))

    # Curtain: vertical folds (sum of sines) with dark creases, slight hue cast.
    folds = np.zeros((h, w), np.float32)
    for _ in range(4):
        freq = rng.uniform(3, 14)
        folds += np.sin(2 * np.pi * (freq * xn + 0.15 * yn * rng.uniform(-1, 1)) + rng.uniform(0, 2 * np.pi))
    folds /= 4
    shade = np.clip(0.6 + 0.5 * folds + 0.05 * _smooth_noise(rng, h, w, 40), 0.15, 1.25)
    curtain_rgb = np.array([rng.uniform(20, 60), rng.uniform(45, 95), rng.uniform(140, 210)], np.float32)
    cast = rng.uniform(-1, 1)  # <0 cyan, >0 purple
    curtain_rgb[0] += 25 * max(cast, 0)
    curtain_rgb[1] += 30 * max(-cast, 0)
    img = shade[..., None] * curtain_rgb

    # Foil on the table: bright, slightly bluish, crumpled texture and specular glints.
    foil_level = rng.uniform(185, 235)
    foil = foil_level * (0.92 + 0.08 * _smooth_noise(rng, h, w, 12))[..., None] * np.array([0.97, 0.98, 1.0])
    foil = foil + np.array([-10, -4, 12], np.float32) * rng.uniform(0, 1.5)
    glints = np.clip(_smooth_noise(rng, h, w, 6) - 1.6, 0, None) * 200
    foil = foil + glints[..., None]
    img[table:] = foil[table:]

    truth = np.zeros((h, w), bool)
    if with_dough:
        cx = rng.uniform(0.25, 0.75) * w
        half_w = rng.uniform(0.07, 0.16) * w
        top_h = rng.uniform(0.08, 0.2) * h
        power = rng.uniform(2.0, 6.0)
        t = np.abs(xx - cx) / half_w
        prof = np.where(t < 1, top_h * np.power(np.clip(1 - t**power, 0, 1), 1 / power), 0)
        # Irregular top edge, as hand-formed dough has.
        prof = prof * (1 + 0.06 * _smooth_noise(rng, 1, w, 20)[0])
        dough = (yy < table) & (yy >= table - prof)
        # Cast shadow on the foil to the right of and below the dough.
        shadow = cv2.GaussianBlur(np.roll(dough, int(0.03 * w), axis=1).astype(np.float32), (0, 0), 0.02 * w)
        img[table:] *= (1 - 0.45 * shadow[table:])[..., None]
        base_green = np.array([rng.uniform(40, 110), rng.uniform(140, 200), rng.uniform(30, 90)], np.float32)
        # Shading: lit from the top left, darker towards the table and the far side.
        height_frac = np.clip((table - yy) / max(top_h, 1), 0, 1)
        light = 0.45 + 0.55 * height_frac - 0.15 * (xx - cx) / half_w
        light = np.clip(light + 0.05 * _smooth_noise(rng, h, w, 10), 0.35, 1.15)
        dough_rgb = light[..., None] * base_green
        img = np.where(dough[..., None], dough_rgb, img)
        truth = dough

    if with_gripper:
        # Two grey fingertips coming from the top, one possibly overlapping the dough.
        gx = rng.uniform(0.2, 0.8) * w
        fw = rng.uniform(0.03, 0.06) * w
        gap = rng.uniform(0.0, 0.15) * w
        bottom = rng.uniform(0.35, 0.8) * h
        for left in (gx - gap / 2 - fw, gx + gap / 2):
            finger = (xx >= left) & (xx < left + fw) & (yy < bottom)
            grey = rng.uniform(90, 170)
            edge = 0.8 + 0.2 * np.cos(np.pi * (xx - left) / fw - np.pi / 2) ** 2
            img = np.where(finger[..., None], (grey * edge)[..., None] * np.array([1.0, 1.0, 1.03]), img)
            truth = truth & ~finger

    # Lighting gradient and vignette, sensor noise, JPEG.
    gain = rng.uniform(0.75, 1.15) * (1 + 0.2 * (xn - 0.5) * rng.uniform(-1, 1))
    vignette = 1 - 0.35 * ((xn - 0.5) ** 2 + (yn - 0.5) ** 2)
    img = img * (gain * vignette)[..., None] + rng.normal(0, rng.uniform(2, 8), size=img.shape)
    img = np.clip(img, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    img = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return Photo(image=img, truth=truth)


@pytest.fixture
def photo_factory():
    return make_photo
