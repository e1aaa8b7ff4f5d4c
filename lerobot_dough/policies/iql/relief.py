"""The dough's relief read from the policy image: a precise input next to the encoder's features.

The reward's mask (``reward.mask.dough_mask``, the colour thresholds of ``constants``) finds the dough in the
image, and ``reward.goals.relief_from_mask`` turns it into the goal's format: per image column, the dough's
height above the table. ``observation.relief`` is the dough's relief followed by the goal's, so the heads can
compare the two column by column. A frozen contrastive encoder's features place the dough only coarsely, to
about a gripper finger's width.

Two frames (``IQLConfig.relief_frame``): ``"image"``, the image's columns as they are, or ``"gripper"``, both
reliefs sampled in a window centred on the gripper's x (``RELIEF_WINDOW`` image widths, zero beyond the image),
so that the same dough next to the gripper reads the same wherever it stands.

:class:`DoughReliefProcessorStep` adds it to the observation in the policy's pre-processor, before
normalisation (it needs the raw gripper x), so a checkpoint still takes the camera image, the state and the
goal, in ``lerobot-eval`` as in the fast trainer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import ProcessorStep, ProcessorStepRegistry
from torch import Tensor

from lerobot_dough.constants import GOAL_WIDTH, OBS_GOAL, OBS_IMAGE, OBS_RELIEF, OBS_STATE
from lerobot_dough.policies.iql.configuration_iql import (
    RELIEF_DIM,
    RELIEF_FRAMES,
    RELIEF_SAMPLES,
    relief_feature,
)
from lerobot_dough.reward.goals import relief_from_mask, resample_goal
from lerobot_dough.reward.mask import dough_mask

#: Width of the gripper-centred window, in image widths: 0.75 either side reaches every column from any gripper
#: place in the middle of the image (Place R's goal is 0.2 away from its block, a game goal up to ~0.6).
RELIEF_WINDOW: float = 1.5


def image_relief(images: Tensor) -> Tensor:
    """(B, 3, H, W) float RGB images in [0, 1] -> (B, GOAL_WIDTH) dough reliefs, on the images' device."""
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"image_relief takes (B, 3, H, W) images, got {tuple(images.shape)}.")
    pixels = (images.detach().clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
    pixels = pixels.permute(0, 2, 3, 1).cpu().numpy()
    out = np.empty((len(pixels), GOAL_WIDTH), dtype=np.float32)
    for i, image in enumerate(pixels):
        relief = relief_from_mask(dough_mask(np.ascontiguousarray(image)))
        out[i] = relief if relief.shape[0] == GOAL_WIDTH else resample_goal(relief, GOAL_WIDTH)
    return torch.from_numpy(out).to(images.device)


def centred(relief: Tensor, x: Tensor) -> Tensor:
    """(B, W) reliefs over the image width, (B,) centres in [0, 1] -> (B, RELIEF_SAMPLES) window samples.

    Linear interpolation between column centres; 0 (no dough) beyond the image.
    """
    width = relief.shape[-1]
    offsets = torch.linspace(-RELIEF_WINDOW / 2, RELIEF_WINDOW / 2, RELIEF_SAMPLES, device=relief.device)
    column = (x[:, None].to(relief.dtype) + offsets[None, :]) * width - 0.5
    left = torch.floor(column)
    frac = column - left
    left = left.long()
    padded = torch.nn.functional.pad(relief, (1, 1))  # index -1 and width read 0
    lo = padded.gather(1, (left + 1).clamp(0, width + 1))
    hi = padded.gather(1, (left + 2).clamp(0, width + 1))
    inside = (column > -1.0) & (column < width)
    return torch.where(inside, lo * (1.0 - frac) + hi * frac, torch.zeros_like(lo))


def relief_observation(images: Tensor, states: Tensor, goals: Tensor, frame: str = "image") -> Tensor:
    """``observation.relief`` of (..., 3, H, W) images, (..., 4) raw states and (..., GOAL_WIDTH) goals."""
    if frame not in RELIEF_FRAMES:
        raise ValueError(f"relief_frame must be one of {RELIEF_FRAMES}, got {frame!r}.")
    lead = images.shape[:-3]
    images = images.reshape(-1, *images.shape[-3:])
    x = states.reshape(-1, states.shape[-1])[:, 0]
    goals = goals.reshape(-1, goals.shape[-1]).to(torch.float32)
    if goals.shape[-1] != GOAL_WIDTH:
        raise ValueError(f"{OBS_GOAL} must have {GOAL_WIDTH} columns, got {goals.shape[-1]}.")
    dough = image_relief(images)
    if frame == "gripper":
        dough, goals = centred(dough, x), centred(goals, x)
    out = torch.cat([dough, goals], dim=-1)
    return out.reshape(*lead, RELIEF_DIM)


@ProcessorStepRegistry.register("dough_relief")
@dataclass
class DoughReliefProcessorStep(ProcessorStep):
    """Pre-processing: adds ``observation.relief`` (see the module docstring) from the image, state and goal."""

    enabled: bool = True
    frame: str = "image"

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        if not self.enabled:
            return transition
        observation = transition.get(TransitionKey.OBSERVATION) or {}
        missing = [k for k in (OBS_IMAGE, OBS_STATE, OBS_GOAL) if k not in observation]
        if missing:
            raise KeyError(
                f"the relief input is read from {OBS_IMAGE}, {OBS_STATE} and {OBS_GOAL}; missing {missing}"
            )
        relief = relief_observation(
            observation[OBS_IMAGE], observation[OBS_STATE], observation[OBS_GOAL], self.frame
        )
        new_transition = transition.copy()
        new_transition[TransitionKey.OBSERVATION] = {**observation, OBS_RELIEF: relief}
        return new_transition

    def get_config(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "frame": self.frame}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        if self.enabled:
            features.setdefault(PipelineFeatureType.OBSERVATION, {})[OBS_RELIEF] = relief_feature()
        return features
