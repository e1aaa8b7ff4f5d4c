"""Observation and action features shared by every dough robot, so sim and real record identical data.

The robots' float keys are ``x.pos, y.pos, gamma.pos, d.pos`` (:data:`ACTION_KEYS`, :data:`STATE_KEYS`):
LeRobot's ``lerobot-rollout`` routes only robot floats ending in ``.pos`` / ``.vel`` to the policy and the
recorded dataset, and ``lerobot-record`` / ``lerobot-rollout`` turn them into one vector each (``action`` and
``observation.state``, with these names). The camera key (an ``(H, W, 3)`` entry) becomes the video column
``observation.images.front``. ``lerobot-dough record`` instead writes the dough schema (``observation.image`` at
policy size, goal and reward columns, vector names ``x, y, gamma, d``).

Data recorded with the stock tools before the ``.pos`` suffix (vector names ``x, y, gamma, d``) stays valid:
:func:`vector_from_robot_dict`, :func:`state_from_observation` and ``lerobot-dough label`` (``dataset.labelling.vector_columns``)
accept both spellings, and the robots' ``send_action`` takes either key set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lerobot_dough.actions import InvalidActionError, as_action
from lerobot_dough.constants import (
    ACTION_NAMES,
    DISPLAY_IMAGE_HW,
    POLICY_IMAGE_SIZE,
    ROBOT_POSITION_SUFFIX,
    STATE_NAMES,
)
from lerobot_dough.reward.iou import resize_for_reward

#: Observation key of the side-view camera image (display size, RGB uint8, HWC).
CAMERA_KEY: str = "front"
#: Action dict keys, in vector order (the dough vector names with LeRobot's position suffix).
ACTION_KEYS: tuple[str, ...] = tuple(name + ROBOT_POSITION_SUFFIX for name in ACTION_NAMES)
#: Absolute state dict keys, in vector order.
STATE_KEYS: tuple[str, ...] = tuple(name + ROBOT_POSITION_SUFFIX for name in STATE_NAMES)
#: The keys and vector names of stock recordings made before the suffix (still read everywhere).
LEGACY_KEYS: tuple[str, ...] = ACTION_NAMES


def dough_action_features() -> dict[str, type]:
    """The ``action_features`` of every dough robot: ``{"x.pos": float, ..., "d.pos": float}``."""
    return dict.fromkeys(ACTION_KEYS, float)


def dough_observation_features(camera_key: str = CAMERA_KEY) -> dict[str, type | tuple]:
    """The ``observation_features``: the absolute state floats plus the display-size camera image."""
    return {**dict.fromkeys(STATE_KEYS, float), camera_key: (*DISPLAY_IMAGE_HW, 3)}


def robot_action_dict(vector: np.ndarray | Sequence[float]) -> dict[str, float]:
    """A (4,) action/state vector as a robot's dict ``{"x.pos": .., "y.pos": .., "gamma.pos": .., "d.pos": ..}``."""
    arr = np.asarray(vector, dtype=np.float64).reshape(-1)
    return {k: float(v) for k, v in zip(ACTION_KEYS, arr, strict=True)}


def dough_dict_from_robot_dict(values: Mapping[str, object], *, name: str = "action") -> dict[str, object]:
    """A robot dict (the ``.pos`` keys or the older plain ones) under the plain ``x, y, gamma, d`` keys.

    Only the names are checked: the values are validated once, where the action is executed.
    """
    for keys in (ACTION_KEYS, LEGACY_KEYS):
        if set(values) == set(keys):
            return {plain: values[k] for plain, k in zip(LEGACY_KEYS, keys, strict=True)}
    closest = max((ACTION_KEYS, LEGACY_KEYS), key=lambda keys: len(set(keys) & set(values)))
    missing = [k for k in closest if k not in values]
    unknown = [k for k in values if k not in closest]
    raise InvalidActionError(
        f"{name}: missing key(s) {missing}, unknown key(s) {unknown}; a dough robot takes {list(ACTION_KEYS)} "
        f"(or the older {list(LEGACY_KEYS)})"
    )


def vector_from_robot_dict(
    values: Mapping[str, object], *, name: str = "action", in_range: bool = False
) -> np.ndarray:
    """The validated (4,) vector of a robot dict with the ``.pos`` keys or the older plain ``x, y, gamma, d``."""
    plain = dough_dict_from_robot_dict(values, name=name)
    return as_action([plain[k] for k in LEGACY_KEYS], name=name, in_range=in_range)  # type: ignore[misc]


def state_from_observation(observation: Mapping[str, object]) -> np.ndarray:
    """The float32 (4,) absolute state ``<x, y, gamma, d>`` of a robot observation dict (either key set)."""
    for keys in (STATE_KEYS, LEGACY_KEYS):
        if all(k in observation for k in keys):
            return np.array([float(observation[k]) for k in keys], dtype=np.float32)  # type: ignore[arg-type]
    missing = [k for k in STATE_KEYS if k not in observation]
    raise KeyError(f"observation lacks state key(s) {missing}; expected {list(STATE_KEYS)}")


def policy_image(display_image: np.ndarray, size: int = POLICY_IMAGE_SIZE) -> np.ndarray:
    """Resize a display image (H, W, 3) to the square policy image (same field of view, design.md).

    The same resize the simulated cell and the IQL pre-processor apply (``reward.iou.resize_for_reward``).
    """
    img = np.asarray(display_image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    return resize_for_reward(img.astype(np.uint8, copy=False), size)
