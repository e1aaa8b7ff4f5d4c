"""Observation and action features shared by every dough robot, so sim and real record identical data.

LeRobot's ``lerobot-record`` turns a robot's float features into one vector each: the action keys below become
``action`` with names ``x, y, gamma, d`` and the state keys ``observation.state`` with the same names; the camera
key (an ``(H, W, 3)`` entry) becomes the video column ``observation.images.front``. ``lerobot-dough record``
instead writes the dough schema (``observation.image`` at policy size, goal and reward columns).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import cv2
import numpy as np

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION_NAMES,
    DISPLAY_IMAGE_HW,
    GAMMA_INDEX,
    GAMMA_VALUES,
    POLICY_IMAGE_SIZE,
    STATE_NAMES,
)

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


def action_to_array(action: Mapping[str, float] | np.ndarray) -> np.ndarray:
    """Validate an absolute action (dict with ``ACTION_KEYS`` or a (4,) array) into a float64 (4,) array.

    Raises ``ValueError`` naming the problem for missing/unknown keys, a wrong shape, NaN/inf values or a
    ``gamma`` that is not one of -1, 0, 1 (after rounding: policies output reals). Range clamping of
    ``x, y, d`` is the robot's job (it reports what it clamped), not this function's.
    """
    if isinstance(action, Mapping):
        missing = [k for k in ACTION_KEYS if k not in action]
        if missing:
            raise ValueError(f"action is missing key(s) {missing}; expected keys {list(ACTION_KEYS)}")
        unknown = [k for k in action if k not in ACTION_KEYS]
        if unknown:
            raise ValueError(f"action has unknown key(s) {unknown}; expected keys {list(ACTION_KEYS)}")
        values = [action[k] for k in ACTION_KEYS]
    else:
        values = action
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action values must be numbers, got {values!r}") from exc
    if arr.shape != (len(ACTION_KEYS),):
        raise ValueError(
            f"action must have {len(ACTION_KEYS)} values <x, y, gamma, d>, got shape {arr.shape}"
        )
    bad = [ACTION_KEYS[i] for i in range(arr.size) if not math.isfinite(arr[i])]
    if bad:
        raise ValueError(f"action value(s) {bad} are NaN or infinite: {arr.tolist()}")
    gamma = round(float(arr[GAMMA_INDEX]))
    if gamma not in GAMMA_VALUES:
        raise ValueError(
            f"action gamma={arr[GAMMA_INDEX]} is not one of {list(GAMMA_VALUES)} (after rounding)"
        )
    arr[GAMMA_INDEX] = gamma
    return arr


def array_to_action(arr: np.ndarray) -> dict[str, float]:
    """A (4,) absolute action/state vector as the robot's action dict."""
    arr = np.asarray(arr, dtype=np.float64).reshape(-1)
    return {k: float(v) for k, v in zip(ACTION_KEYS, arr, strict=True)}


def state_from_observation(observation: Mapping[str, object]) -> np.ndarray:
    """The float32 (4,) absolute state ``<x, y, gamma, d>`` of a robot observation dict."""
    try:
        return np.array([float(observation[k]) for k in STATE_KEYS], dtype=np.float32)  # type: ignore[arg-type]
    except KeyError as exc:
        raise KeyError(f"observation lacks state key {exc}; expected {list(STATE_KEYS)}") from exc


def clip_to_action_range(arr: np.ndarray) -> np.ndarray:
    """Clip x, y, d into the absolute action range of constants.py (gamma untouched)."""
    return np.clip(arr, ABS_ACTION_LOW.astype(np.float64), ABS_ACTION_HIGH.astype(np.float64))


def policy_image(display_image: np.ndarray, size: int = POLICY_IMAGE_SIZE) -> np.ndarray:
    """Resize a display image (H, W, 3) to the square policy image (same field of view, design.md)."""
    img = np.asarray(display_image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    if img.shape[:2] == (size, size):
        return img.astype(np.uint8, copy=False)
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
