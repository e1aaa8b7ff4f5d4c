"""The action and state vector <x, y, gamma, d>: its one validation rule and its relative/absolute forms.

Every layer (simulator, env, recorder, robots, game, policies) checks and converts actions here.

- ``x, y``: normalised image coordinates of the end-effector target (x right, y down) in [0, 1];
  ``gamma`` in {-1, 0, 1} (-90, 0, +90 degrees about the tool axis); ``d`` in [0, 1] (0 closed, 1 open).
  A state has the same four values. Ranges and names are in ``constants.py``.
- :func:`as_action` is the one validation: shape, numbers, finite, ``gamma`` rounded to {-1, 0, 1} (policies
  output reals), and with ``in_range=True`` x, y, d inside the absolute range (up to float32 rounding, then
  clipped). Where an action may leave the range on purpose (a policy's raw output), the cell or robot clamps it
  to its workspace and reports that; this module does not clamp silently.

Relative actions (thesis 5.1.3) as an invertible transform, in NumPy and torch. Datasets store *absolute*
actions; the policy trains on relative values (relative rewards: ``reward.iou.relative_reward``):

- ``dx = x_t - x_state``, ``dy``, ``dd`` likewise (in [-1, 1]);
- ``dgamma = ((gamma_t - gamma_state + 1) mod 3) - 1``: the cyclic step in Z_3 mapped to {-1, 0, 1};

The inverse needs ``observation.state``: ``x_t = x_state + dx`` and ``gamma_t = ((gamma_state + dgamma + 1) mod 3)
- 1`` (``dgamma`` is rounded first, so a policy's continuous output maps to a valid orientation). The gamma part
is exact; the translation/opening part is exact in real arithmetic and, in floating point, bit-exact for values
on a sub-pixel grid (multiples of 2^-16, where ``a - s`` is representable) and within one float32 ulp of 1
(1.2e-7) otherwise, since ``(a - s) + s`` need not round back to ``a``.

The LeRobot processor steps that apply this transform in a policy's pipelines are in
``lerobot_dough.policies.iql.processor_iql``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
import torch

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION_DIM,
    ACTION_NAMES,
    GAMMA_INDEX,
    GAMMA_VALUES,
)

#: Slack of the range check: a value that left [0, 1] by float32 rounding (``(a - s) + s``) is still in range.
RANGE_TOLERANCE = 1e-6


class InvalidActionError(ValueError):
    """An action or state vector that is not <x, y, gamma, d>; the message names the problem."""


def as_vector(
    value: Mapping[str, float] | np.ndarray | list[float] | tuple[float, ...], *, name: str = "action"
) -> np.ndarray:
    """The first half of :func:`as_action`, for any <x, y, gamma, d>-shaped vector (a relative action too): a
    float64 (4,) array of finite numbers, or :class:`InvalidActionError` naming the problem."""
    if isinstance(value, Mapping):
        missing = [k for k in ACTION_NAMES if k not in value]
        unknown = [k for k in value if k not in ACTION_NAMES]
        if missing or unknown:
            raise InvalidActionError(
                f"{name}: missing key(s) {missing}, unknown key(s) {unknown}; expected keys {list(ACTION_NAMES)}"
            )
        value = [value[k] for k in ACTION_NAMES]
    try:
        arr = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidActionError(f"{name}: values must be numbers, got {value!r}") from exc
    if arr.shape != (ACTION_DIM,):
        raise InvalidActionError(
            f"{name}: expected {ACTION_DIM} values <x, y, gamma, d>, got shape {np.shape(value)}"
        )
    bad = [ACTION_NAMES[i] for i in range(ACTION_DIM) if not math.isfinite(arr[i])]
    if bad:
        raise InvalidActionError(f"{name}: {bad} NaN or infinite in {arr.tolist()}")
    return arr


def as_action(
    value: Mapping[str, float] | np.ndarray | list[float] | tuple[float, ...],
    *,
    name: str = "action",
    in_range: bool = False,
) -> np.ndarray:
    """Validate an absolute action or state into a float64 (4,) array with ``gamma`` in {-1, 0, 1}.

    ``value`` is a (4,)-shaped sequence or a mapping with the keys ``x, y, gamma, d`` (a robot's action dict).
    Raises :class:`InvalidActionError` (a ``ValueError``) for missing or unknown keys, non-numbers, a wrong
    shape, NaN or infinite values (:func:`as_vector`), a ``gamma`` that does not round to -1, 0 or 1, and, with
    ``in_range``, ``x, y, d`` outside the absolute range by more than :data:`RANGE_TOLERANCE` (within it they
    are clipped).
    """
    arr = as_vector(value, name=name)
    gamma = round(float(arr[GAMMA_INDEX]))
    if gamma not in GAMMA_VALUES:
        raise InvalidActionError(
            f"{name}: gamma={arr[GAMMA_INDEX]} does not round to one of {list(GAMMA_VALUES)}"
        )
    arr[GAMMA_INDEX] = gamma
    if in_range:
        low, high = ABS_ACTION_LOW.astype(np.float64), ABS_ACTION_HIGH.astype(np.float64)
        if np.any(arr < low - RANGE_TOLERANCE) or np.any(arr > high + RANGE_TOLERANCE):
            raise InvalidActionError(
                f"{name}: {arr.tolist()} is outside the absolute range {low.tolist()}..{high.tolist()} "
                "(x, y, d in [0, 1]; gamma in {-1, 0, 1})"
            )
        arr = np.clip(arr, low, high)
    return arr


def action_to_dict(action: np.ndarray) -> dict[str, float]:
    """A (4,) action/state vector as ``{"x": .., "y": .., "gamma": .., "d": ..}`` (a robot's action dict)."""
    arr = np.asarray(action, dtype=np.float64).reshape(-1)
    return {k: float(v) for k, v in zip(ACTION_NAMES, arr, strict=True)}


ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def _check(action: Any, state: Any) -> None:
    if action.shape[-1] != ACTION_DIM or state.shape[-1] != ACTION_DIM:
        raise ValueError(
            f"actions and states end in {ACTION_DIM} values <x, y, gamma, d>; got shapes "
            f"{tuple(action.shape)} and {tuple(state.shape)}"
        )


def _current_state[ArrayT: (np.ndarray, torch.Tensor)](action: ArrayT, state: ArrayT) -> ArrayT:
    """With ``observation_delta_indices=[0, 1]`` states come as (B, 2, 4): the transform uses s_t (index 0)."""
    if state.ndim == action.ndim + 1:
        return state[..., 0, :]
    return state


def _cyclic[ArrayT: (np.ndarray, torch.Tensor)](g: ArrayT) -> ArrayT:
    """Map an integer-valued array to {-1, 0, 1} modulo 3 (both libraries' ``%`` is non-negative here)."""
    return (g + 1) % 3 - 1


def to_relative_action[ArrayT: (np.ndarray, torch.Tensor)](action_abs: ArrayT, state: ArrayT) -> ArrayT:
    """Absolute action(s) -> relative, for NumPy arrays or torch tensors of shape (..., 4).

    ``state`` broadcasts against ``action_abs`` (e.g. (B, 4) states with (B, T, 4) action chunks need
    ``state[:, None]``); a state with one extra time axis (B, 2, 4) uses its first step.
    """
    _check(action_abs, state)
    state = _current_state(action_abs, state)
    if isinstance(action_abs, torch.Tensor):
        state = torch.as_tensor(state, device=action_abs.device, dtype=action_abs.dtype)
        rel = action_abs - state
        rel[..., GAMMA_INDEX] = _cyclic(
            torch.round(action_abs[..., GAMMA_INDEX]) - torch.round(state[..., GAMMA_INDEX])
        )
        return rel
    action_abs = np.asarray(action_abs)
    state = np.asarray(state)
    dtype = np.result_type(action_abs, state, np.float32)
    rel = (action_abs - state).astype(dtype, copy=False)
    rel[..., GAMMA_INDEX] = _cyclic(
        np.round(action_abs[..., GAMMA_INDEX]) - np.round(state[..., GAMMA_INDEX])
    )
    return rel


def to_absolute_action[ArrayT: (np.ndarray, torch.Tensor)](action_rel: ArrayT, state: ArrayT) -> ArrayT:
    """Relative action(s) -> absolute: the inverse of :func:`to_relative_action` (``dgamma`` is rounded)."""
    _check(action_rel, state)
    state = _current_state(action_rel, state)
    if isinstance(action_rel, torch.Tensor):
        state = torch.as_tensor(state, device=action_rel.device, dtype=action_rel.dtype)
        out = action_rel + state
        out[..., GAMMA_INDEX] = _cyclic(
            torch.round(state[..., GAMMA_INDEX]) + torch.round(action_rel[..., GAMMA_INDEX])
        )
        return out
    action_rel = np.asarray(action_rel)
    state = np.asarray(state)
    dtype = np.result_type(action_rel, state, np.float32)
    out = (action_rel + state).astype(dtype, copy=False)
    out[..., GAMMA_INDEX] = _cyclic(
        np.round(state[..., GAMMA_INDEX]) + np.round(action_rel[..., GAMMA_INDEX])
    )
    return out
