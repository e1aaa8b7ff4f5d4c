"""The IoU reward as a LeRobot reward model (``lerobot.rewards``' registry): ``dough_iou``.

LeRobot 0.6.1 keeps reward models in a registry (``make_reward_model_config(type)``, ``make_reward_model(cfg)``)
whose ``compute_reward(batch)`` gives one reward per sample, e.g. to precompute rewards offline. ``dough_iou`` is
the dough reward there: IoU (thesis Eq. 4.1) of each batch image's dough with its goal, exactly
:func:`lerobot_dough.reward.compute_reward`. It has no weights and needs no training. Importing this module
registers it::

    import lerobot_dough.reward.reward_model  # registers --reward_model.type=dough_iou
    from lerobot.rewards import make_reward_model, make_reward_model_config

    model = make_reward_model(make_reward_model_config("dough_iou", goal="block", device="cpu"))
    rewards = model.compute_reward({"observation.images.front": images})  # (B,) IoUs with the block goal

A whole dataset is labelled (goal, reward and done columns, the policy image) by ``lerobot-dough label``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from lerobot.configs.rewards import RewardModelConfig
from lerobot.rewards.pretrained import PreTrainedRewardModel
from torch import Tensor

from lerobot_dough.constants import GOAL_NAMES, OBS_GOAL, OBS_IMAGE
from lerobot_dough.reward.goals import make_goal
from lerobot_dough.reward.iou import compute_reward

#: The registry name (``make_reward_model_config(REWARD_MODEL_TYPE)``).
REWARD_MODEL_TYPE: str = "dough_iou"


@RewardModelConfig.register_subclass(REWARD_MODEL_TYPE)
@dataclass
class DoughIoUConfig(RewardModelConfig):
    #: Batch key of the camera image ((B, 3, H, W) float in [0, 1], or (B, H, W, 3) uint8); any size, the reward
    #: resizes it to the policy image.
    image_key: str = OBS_IMAGE
    #: Batch key of the per-sample goal relief (B, width); used when the batch has it.
    goal_key: str = OBS_GOAL
    #: Goal shape of every sample when the batch has no goal column (block, dent, split, smooth, snail).
    goal: str = ""
    #: Only the CPU: the reward is computed with OpenCV on the host.
    device: str | None = "cpu"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.goal and self.goal not in GOAL_NAMES:
            raise ValueError(f"goal={self.goal!r}: choose one of {', '.join(GOAL_NAMES)}")


class DoughIoURewardModel(PreTrainedRewardModel):
    """``compute_reward(batch)`` -> (B,) float32 IoUs of the batch's images with their goals."""

    config_class = DoughIoUConfig
    name = REWARD_MODEL_TYPE

    def __init__(self, config: DoughIoUConfig, **kwargs: object) -> None:
        super().__init__(config)
        self.config: DoughIoUConfig = config

    def _goals(self, batch: dict[str, Tensor], n: int) -> np.ndarray:
        if self.config.goal_key in batch:
            return np.asarray(batch[self.config.goal_key].detach().cpu(), dtype=np.float32).reshape(n, -1)
        if not self.config.goal:
            raise KeyError(
                f"the batch has no {self.config.goal_key!r} column: pass goal=<shape> in the reward model's config"
            )
        return np.broadcast_to(make_goal(self.config.goal), (n, make_goal(self.config.goal).shape[0]))

    @torch.no_grad()
    def compute_reward(self, batch: dict[str, Tensor]) -> Tensor:
        if self.config.image_key not in batch:
            raise KeyError(f"the batch has no image {self.config.image_key!r} (its keys: {sorted(batch)})")
        images = batch[self.config.image_key].detach().cpu()
        if images.dtype != torch.uint8:  # LeRobot's (B, 3, H, W) floats in [0, 1], back to the stored bytes
            images = (images.float() * 255.0).round().clamp(0, 255).to(torch.uint8)
        if images.ndim == 4 and images.shape[1] == 3 and images.shape[-1] != 3:
            images = images.permute(0, 2, 3, 1)
        frames = np.ascontiguousarray(images.numpy())
        goals = self._goals(batch, frames.shape[0])
        ious = [compute_reward(frame, goal).iou for frame, goal in zip(frames, goals, strict=True)]
        return torch.tensor(ious, dtype=torch.float32)
