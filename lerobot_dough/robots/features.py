"""Observation and action features shared by every dough robot, so sim and real record identical data.

LeRobot's ``lerobot-record`` turns a robot's float features into one vector each: the action keys below become
``action`` with names ``x, y, gamma, d`` and the state keys ``observation.state`` with the same names; the camera
key (an ``(H, W, 3)`` entry) becomes the video column ``observation.images.front``. ``lerobot-dough record``
instead writes the dough schema (``observation.image`` at policy size, goal and reward columns). Action dicts
are validated and converted by :func:`lerobot_dough.actions.as_action` and :func:`~lerobot_dough.actions.action_to_dict`.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from lerobot_dough.constants import ACTION_NAMES, DISPLAY_IMAGE_HW, POLICY_IMAGE_SIZE, STATE_NAMES

#: Observation key of the side-view camera image (display size, RGB uint8, HWC).
CAMERA_KEY: str = "front"
#: Action dict keys, in vector order (plain names so that LeRobot's vector names match the dough schema).
ACTION_KEYS: tuple[str, ...] = ACTION_NAMES
#: Absolute state dict keys, in vector order.
STATE_KEYS: tuple[str, ...] = STATE_NAMES


def dough_action_features() -> dict[str, type]:
    """The ``action_features`` of every dough robot: ``{"x": float, "y": float, "gamma": float, "d": float}``."""
    return dict.fromkeys(ACTION_KEYS, float)


def dough_observation_features(camera_key: str = CAMERA_KEY) -> dict[str, type | tuple]:
    """The ``observation_features``: the absolute state floats plus the display-size camera image."""
    return {**dict.fromkeys(STATE_KEYS, float), camera_key: (*DISPLAY_IMAGE_HW, 3)}


def state_from_observation(observation: Mapping[str, object]) -> np.ndarray:
    """The float32 (4,) absolute state ``<x, y, gamma, d>`` of a robot observation dict."""
    try:
        return np.array([float(observation[k]) for k in STATE_KEYS], dtype=np.float32)  # type: ignore[arg-type]
    except KeyError as exc:
        raise KeyError(f"observation lacks state key {exc}; expected {list(STATE_KEYS)}") from exc


def policy_image(display_image: np.ndarray, size: int = POLICY_IMAGE_SIZE) -> np.ndarray:
    """Resize a display image (H, W, 3) to the square policy image (same field of view, design.md)."""
    img = np.asarray(display_image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    if img.shape[:2] == (size, size):
        return img.astype(np.uint8, copy=False)
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
