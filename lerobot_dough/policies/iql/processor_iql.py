"""Pre/post-processors of the IQL policy: dough inputs, relative dough actions and normalisation.

Pre-processor: rename -> add batch dim -> dough inputs and absolute-to-relative actions (caches
``observation.state``) -> relative rewards (``relative_rewards``, off by default) -> the dough relief around the
gripper (``relief_input``, off by default; it needs the raw state) -> device -> normalise. Post-processor:
unnormalise -> relative-to-absolute -> cpu.

**The post-processor always hands out absolute actions** ``<x, y, gamma, d>``: the one place that decides is
:class:`AbsoluteActionProcessorStep`, which adds the cached state back exactly when the policy learned relative
actions (its paired pre-processor step is enabled). Checkpoints saved with the former ``output_to="relative"``
(a disabled absolute step) therefore load and act as before, only with the state added here instead of by the
caller: the same float32 arithmetic (``lerobot_dough.actions``), so the same actions.

The dough inputs (:class:`RelativeActionProcessorStep`, the step every IQL checkpoint's pre-processor has) let a
robot's observation reach the policy as LeRobot's ``lerobot-rollout`` builds it: a camera frame of any size
becomes the square policy image (the same area resize the simulated cell and ``robots.features.policy_image``
apply), and without an ``observation.goal`` the goal is read from the batch's ``task`` (an evaluation task id or
a goal name, ``envs.dough_env.task_goal``: ``--task=dent``). Both are no-ops for what datasets and the env give.

The steps are the dough cell's own (cyclic orientation step in Z_3, one action per observation), not LeRobot's
``RelativeActionsProcessorStep`` pair: that pair anchors action *chunks* and ``lerobot-rollout``'s synchronous
engine refuses it because cached chunk actions would drift; IQL's ``select_action`` computes every action from
the observation it is given, so nothing drifts. The pair is linked when both are built in one thread, as
LeRobot's loaders build a checkpoint's pre-processor and then its post-processor (:data:`_LINK`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from torch import Tensor

from lerobot_dough.actions import to_absolute_action, to_relative_action
from lerobot_dough.constants import OBS_GOAL, OBS_IMAGE, OBS_IOU, OBS_STATE, POLICY_IMAGE_SIZE
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.relief import DoughReliefProcessorStep
from lerobot_dough.reward.iou import relative_reward, resize_for_reward

#: The pre-processor step built last in this thread, for the post-processor step built next (LeRobot loads the
#: two pipelines separately and links only its own relative/absolute classes).
_LINK = threading.local()

# --- Dough action steps (their registry names are saved in checkpoints: keep them) ------------------------


def _square_image(image: Tensor, size: int) -> Tensor:
    """(B, 3, H, W) float images in [0, 1] -> (B, 3, size, size): the uint8 area resize of the policy image."""
    frames = (image.detach().cpu() * 255.0).round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    resized = np.stack([resize_for_reward(np.ascontiguousarray(f), size) for f in frames])
    return torch.from_numpy(resized).permute(0, 3, 1, 2).to(image.device, image.dtype).div(255.0)


def _goal_from_task(task: Any, batch: int, like: Tensor) -> Tensor:
    """The goal reliefs (B, GOAL_WIDTH) the batch's task names (``--task=dent``) stand for."""
    from lerobot_dough.envs.dough_env import task_goal

    tasks = [task] * batch if isinstance(task, str) else list(task)
    if len(tasks) != batch or not all(isinstance(t, str) and t for t in tasks):
        raise KeyError(
            f"the policy needs {OBS_GOAL!r}: give it in the observation or name the goal as the task "
            f"(lerobot-rollout --task=<evaluation task id or goal name>), got task={task!r}"
        )
    try:
        goals = np.stack([task_goal(t) for t in tasks])
    except ValueError as exc:
        raise ValueError(f"the task names the policy's goal: {exc}") from exc
    return torch.from_numpy(goals).to(like.device, torch.float32)


@ProcessorStepRegistry.register("dough_relative_action")
@dataclass
class RelativeActionProcessorStep(ProcessorStep):
    """Pre-processing: the dough inputs, and absolute ``action`` -> relative using ``observation.state``.

    ``enabled``: the policy learns relative actions (the training action is converted; the state is cached for
    the paired :class:`AbsoluteActionProcessorStep` either way). ``image_size``: the square side of the policy
    image; a camera frame of another size is resized to it (None, in checkpoints saved before the field: only
    frames that are not square, to ``POLICY_IMAGE_SIZE``). Without ``observation.goal`` in the observation, the
    goal comes from the complementary data's ``task`` when one is given (see the module docstring).
    """

    enabled: bool = True
    image_size: int | None = None
    _last_state: Tensor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        _LINK.relative_step = self

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        new_transition = transition.copy()
        prepared = self._policy_inputs(observation, transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        if prepared is not observation:
            new_transition[TransitionKey.OBSERVATION] = observation = prepared
        state = observation.get(OBS_STATE)
        if state is not None:
            # At inference the state may come as (B, 2, 4) too: keep s_t for the postprocessor.
            self._last_state = state[..., 0, :] if state.ndim == 3 else state
        if not self.enabled:
            return new_transition
        action = transition.get(TransitionKey.ACTION)
        if action is None or state is None:
            return new_transition
        new_transition[TransitionKey.ACTION] = to_relative_action(action, state)
        return new_transition

    def _policy_inputs(self, observation: dict[str, Any], complementary: dict[str, Any]) -> dict[str, Any]:
        image = observation.get(OBS_IMAGE)
        if not isinstance(image, Tensor) or image.ndim != 4:
            return observation
        height, width = image.shape[-2:]
        size = self.image_size or POLICY_IMAGE_SIZE
        resize = (height, width) != (size, size) and (self.image_size is not None or height != width)
        task = complementary.get("task")
        needs_goal = (
            OBS_GOAL not in observation and bool(task) and any(task if not isinstance(task, str) else [task])
        )
        if not (resize or needs_goal):
            return observation
        observation = dict(observation)
        if resize:
            observation[OBS_IMAGE] = _square_image(image, size)
        if needs_goal:
            observation[OBS_GOAL] = _goal_from_task(task, image.shape[0], image)
        return observation

    def get_cached_state(self) -> Tensor | None:
        """The ``observation.state`` of the last pre-processed batch (the reference of the relative actions)."""
        return self._last_state

    def reset(self) -> None:
        self._last_state = None

    def get_config(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "image_size": self.image_size}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@ProcessorStepRegistry.register("dough_absolute_action")
@dataclass
class AbsoluteActionProcessorStep(ProcessorStep):
    """Post-processing: the policy's relative action -> absolute, with the state its paired step cached.

    The one rule: the state is added back exactly when the paired step is enabled (the policy learned relative
    actions). ``enabled`` is what checkpoints saved before this rule wrote (``output_to``); it is read and
    ignored, so that their post-processors hand out absolute actions too.
    """

    enabled: bool = True
    relative_step: RelativeActionProcessorStep | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.relative_step is None:
            self.relative_step = getattr(_LINK, "relative_step", None)
        _LINK.relative_step = None

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        if self.relative_step is None:
            raise RuntimeError(
                "AbsoluteActionProcessorStep has no paired RelativeActionProcessorStep: build or load the "
                "pre-processor right before the post-processor (LeRobot's make_pre_post_processors does)"
            )
        if not self.relative_step.enabled:
            return transition  # the policy learned absolute actions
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
        return {"enabled": self.relative_step.enabled if self.relative_step is not None else self.enabled}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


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
    image_key = config.image_key
    size = config.image_features[image_key].shape[-1] if image_key is not None else POLICY_IMAGE_SIZE
    rel_step = RelativeActionProcessorStep(enabled=config.uses_relative_actions, image_size=int(size))
    abs_step = AbsoluteActionProcessorStep(relative_step=rel_step)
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
