"""Pre/post-processors of the IQL policy: relative dough actions and normalisation.

Pre-processor: rename -> add batch dim -> absolute-to-relative dough actions (caches ``observation.state``)
-> relative rewards (``relative_rewards``, off by default) -> the dough relief around the gripper
(``relief_input``, off by default; it needs the raw state) -> device -> normalise. Post-processor: unnormalise -> relative-to-absolute -> cpu. The relative-to-absolute
step is off by default (``output_to="relative"``: the dough env's default action mode takes the relative
action); with ``output_to="absolute"`` it adds ``observation.state`` back (absolute-mode env, robot).

The conversion steps are the dataset package's (``lerobot_dough.actions``: ``dx = x - x_state``
for x, y, d and the cyclic orientation step in Z_3); they subclass LeRobot's Relative/AbsoluteActions steps, so
LeRobot re-links the pair after loading a checkpoint (``_reconnect_relative_absolute_steps``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import (
    AbsoluteActionsProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    RelativeActionsProcessorStep,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from torch import Tensor

from lerobot_dough.actions import to_absolute_action, to_relative_action
from lerobot_dough.constants import OBS_GOAL, OBS_IOU, OBS_STATE
from lerobot_dough.policies.iql.configuration_iql import OUTPUT_ABSOLUTE, IQLConfig
from lerobot_dough.policies.iql.relief import DoughReliefProcessorStep
from lerobot_dough.reward.iou import relative_reward

# --- Dough action steps (their registry names are saved in checkpoints: keep them) ------------------------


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


#: Smallest standard deviation used for mean/std normalisation. A feature that is constant in a small dataset
#: (gamma always 0, a goal column that is always empty) would otherwise be divided by LeRobot's eps (1e-8),
#: and any new value at run time would become ~1e8: the policy would output NaN.
STD_FLOOR = 1e-2
#: The gripper state <x, y, gamma, d> gets a larger floor, 5 % of its [0, 1] range: demonstrations of a
#: closed-tool task barely vary d, and with the general floor a drift of 0.05 in it read as five standard
#: deviations, which a policy's own small errors then drove further over an episode (seen in the simulator).
STATE_STD_FLOOR = 5e-2


def safe_stats(dataset_stats: dict[str, dict[str, Tensor]] | None) -> dict[str, dict[str, Tensor]] | None:
    """Dataset statistics with a floor under every std, and the goal left unnormalised.

    The goal relief is already in image units (fraction of the image height, in [0, 1]); per-column statistics
    of it mostly describe where goals happened to lie in the dataset, not a scale to remove.
    """
    if dataset_stats is None:
        return None
    out: dict[str, dict[str, Tensor]] = {}
    for key, stats in dataset_stats.items():
        stats = dict(stats)
        if "std" in stats:
            std = torch.as_tensor(stats["std"], dtype=torch.float32)
            if key == OBS_GOAL:
                stats["mean"] = torch.zeros_like(std)
                std = torch.ones_like(std)
            stats["std"] = torch.clamp(std, min=STATE_STD_FLOOR if key == OBS_STATE else STD_FLOOR)
        out[key] = stats
    return out


def make_iql_pre_post_processors(
    config: IQLConfig,
    dataset_stats: dict[str, dict[str, Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """The IQL processor pair (see the module docstring); relative steps are active for dough actions only."""
    config.resolve_action_mode()
    s = make_default_policy_processor_steps(config, safe_stats(dataset_stats))
    relative = config.uses_relative_actions
    rel_step = RelativeActionProcessorStep(enabled=relative)
    abs_step = AbsoluteActionProcessorStep(
        enabled=relative and config.output_to == OUTPUT_ABSOLUTE, relative_step=rel_step
    )
    return make_policy_processor_pipelines(
        input_steps=[
            s.rename_observations,
            s.add_batch_dim,
            rel_step,
            RelativeRewardProcessorStep(enabled=config.relative_rewards),
            DoughReliefProcessorStep(enabled=config.relief_input, frame=config.relief_frame),
            s.to_device,
            s.normalize,
        ],
        output_steps=[s.unnormalize, abs_step, s.to_cpu],
    )
