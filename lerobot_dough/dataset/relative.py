"""Relative actions and rewards (thesis 5.1.3) as an invertible transform, in NumPy, torch and as LeRobot steps.

Datasets store *absolute* actions ``<x, y, gamma, d>`` and rewards IoU(s_{t+1}). The policy trains on relative
values (docs/design.md):

- ``dx = x_t - x_state``, ``dy``, ``dd`` likewise (in [-1, 1]);
- ``dgamma = ((gamma_t - gamma_state + 1) mod 3) - 1``: the cyclic step in Z_3 mapped to {-1, 0, 1};
- relative reward = IoU(s_{t+1}) - IoU(s_t) = ``next.reward - observation.iou`` (0 for the terminal frame).

The inverse needs ``observation.state``: ``x_t = x_state + dx`` and ``gamma_t = ((gamma_state + dgamma + 1) mod 3)
- 1`` (``dgamma`` is rounded first, so a policy's continuous output maps to a valid orientation). The gamma part
is exact; the translation/opening part is exact in real arithmetic and, in floating point, bit-exact for values
on a sub-pixel grid (multiples of 2^-16, where ``a - s`` is representable) and within one float32 ulp of 1
(1.2e-7) otherwise, since ``(a - s) + s`` need not round back to ``a``.

The processor steps subclass LeRobot's ``RelativeActionsProcessorStep`` / ``AbsoluteActionsProcessorStep``, so
``lerobot.policies.factory`` re-wires a loaded pre/post-processor pair exactly as it does for its own steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import (
    AbsoluteActionsProcessorStep,
    ProcessorStep,
    ProcessorStepRegistry,
    RelativeActionsProcessorStep,
)

from lerobot_dough.constants import ACTION_DIM, GAMMA_INDEX, OBS_IOU, OBS_STATE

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


def relative_reward[ArrayT: (np.ndarray, torch.Tensor)](reward: ArrayT, iou: ArrayT) -> ArrayT:
    """IoU(s_{t+1}) - IoU(s_t) from ``next.reward`` and ``observation.iou`` (first step if it has a time axis)."""
    if iou.ndim == reward.ndim + 1:
        iou = iou[..., 0]
    if isinstance(reward, torch.Tensor):
        return reward - torch.as_tensor(iou, device=reward.device, dtype=reward.dtype)
    return np.asarray(reward) - np.asarray(iou)


def absolute_reward[ArrayT: (np.ndarray, torch.Tensor)](rel_reward: ArrayT, iou: ArrayT) -> ArrayT:
    """Inverse of :func:`relative_reward`: IoU(s_{t+1}) = relative reward + IoU(s_t)."""
    if iou.ndim == rel_reward.ndim + 1:
        iou = iou[..., 0]
    if isinstance(rel_reward, torch.Tensor):
        return rel_reward + torch.as_tensor(iou, device=rel_reward.device, dtype=rel_reward.dtype)
    return np.asarray(rel_reward) + np.asarray(iou)


# --- LeRobot processor steps ------------------------------------------------------------------------------------


@ProcessorStepRegistry.register("dough_relative_action")
@dataclass
class RelativeActionProcessorStep(RelativeActionsProcessorStep):
    """Pre-processing: absolute ``action`` -> relative, using ``observation.state`` (cached for the inverse).

    With no action in the transition (inference) it only caches the state.
    """

    enabled: bool = True

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        state = observation.get(OBS_STATE)
        if state is not None:
            # At inference the state may come as (B, 2, 4) too: keep s_t for the postprocessor.
            self._last_state = state[..., 0, :] if state.ndim == 3 else state
        if not self.enabled:
            return transition
        action = transition.get(TransitionKey.ACTION)
        if action is None or state is None:
            return transition
        new_transition = transition.copy()
        new_transition[TransitionKey.ACTION] = to_relative_action(action, state)
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"enabled": self.enabled}


@ProcessorStepRegistry.register("dough_absolute_action")
@dataclass
class AbsoluteActionProcessorStep(AbsoluteActionsProcessorStep):
    """Post-processing: the policy's relative action -> absolute, with the state its paired step cached."""

    enabled: bool = True

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        if not self.enabled:
            return transition
        if self.relative_step is None:
            raise RuntimeError(
                "AbsoluteActionProcessorStep needs its paired RelativeActionProcessorStep (relative_step=None)"
            )
        state = self.relative_step.get_cached_state()
        if state is None:
            raise RuntimeError(
                "AbsoluteActionProcessorStep: no observation.state cached; run the preprocessor first"
            )
        action = transition.get(TransitionKey.ACTION)
        if action is None:
            return transition
        if action.ndim == state.ndim + 1:  # an action chunk (B, T, 4) for one state (B, 4)
            state = state.unsqueeze(-2)
        new_transition = transition.copy()
        new_transition[TransitionKey.ACTION] = to_absolute_action(action, state)
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"enabled": self.enabled}


@ProcessorStepRegistry.register("dough_relative_reward")
@dataclass
class RelativeRewardProcessorStep(ProcessorStep):
    """Pre-processing: ``next.reward`` (IoU(s_{t+1})) -> IoU(s_{t+1}) - IoU(s_t) using ``observation.iou``."""

    enabled: bool = True

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        if not self.enabled:
            return transition
        reward = transition.get(TransitionKey.REWARD)
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        iou = observation.get(OBS_IOU)
        if not isinstance(reward, torch.Tensor):
            return transition  # a scalar placeholder (inference): nothing to convert
        if iou is None:
            raise KeyError(f"RelativeRewardProcessorStep needs {OBS_IOU!r} in the observation (IoU of s_t)")
        new_transition = transition.copy()
        new_transition[TransitionKey.REWARD] = relative_reward(reward, iou)
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"enabled": self.enabled}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features
