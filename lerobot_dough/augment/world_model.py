"""U_theta: the dynamics model, image s_t + action a_t -> image s_{t+1} (thesis 5.2.2, Eq. 5.2).

A :class:`~lerobot_dough.augment.unet.ConditionalUNet` conditioned on the absolute action and the current state
(both ``<x, y, gamma, d>``, gamma mapped to [0, 1]); ~4M parameters at the default width. Two choices address the
failure modes of thesis 5.2.2 / 7.2:

* ``residual=True`` predicts ``s_{t+1} - s_t``: where nothing moves the output is the input, so lighting and
  untouched dough (e.g. a dent) do not drift or vanish over a predicted trajectory.
* Random-resize-crop regularisation (``crop_scale``) crops ``s_t`` and ``s_{t+1}`` with the *same* window and maps
  the action and state positions through it (``x' = (x - x0) / u``). Input and target then share one
  magnification, so the model never learns "output = magnified input", the cause of the step-wise magnification
  the thesis observed when crops were drawn independently (and in the diffusion model, see diffusion.py).

``dough_weight`` > 0 up-weights the squared error on the dough (the union of the dough masks of ``s_t`` and
``s_{t+1}``, dilated by ``dough_dilate`` px) by ``1 + dough_weight``. The dough covers a few percent of the image,
so plain MSE spends the model's capacity on the gripper and the background, while Table 6.1 and the reward only
look at the dough.

:meth:`WorldModel.unrolled_loss` trains for rollouts (Algorithm 1 feeds every prediction back): k steps from a
true s_t with the true actions, each step's input being the previous prediction, the loss on every step. A
one-step model only ever sees clean inputs and its small blur compounds along a trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from lerobot_dough.augment.imaging import dough_masks, random_resized_crop_batch
from lerobot_dough.augment.unet import ConditionalUNet, UNetConfig
from lerobot_dough.constants import ACTION_DIM, GAMMA_INDEX


@dataclass
class WorldModelConfig:
    image_size: int = 128
    base_channels: int = 36
    channel_mults: tuple[int, ...] = (1, 2, 4, 4)
    blocks_per_level: int = 1
    residual: bool = True
    condition_on_state: bool = True
    #: (low, high) scale of the paired random-resize-crop regularisation; None disables it
    crop_scale: tuple[float, float] | None = None
    #: extra weight of the squared error on dough pixels (0 = the thesis's plain MSE, Eq. 5.2)
    dough_weight: float = 0.0
    dough_dilate: int = 1
    extra: dict = field(default_factory=dict)

    def unet_config(self) -> UNetConfig:
        cond_dim = ACTION_DIM * (2 if self.condition_on_state else 1)
        return UNetConfig(
            cond_dim=cond_dim,
            base_channels=self.base_channels,
            channel_mults=tuple(self.channel_mults),
            blocks_per_level=self.blocks_per_level,
            cond_scale=1000.0,
        )


def _normalise(vec: torch.Tensor) -> torch.Tensor:
    """<x, y, gamma, d> with gamma in {-1, 0, 1} -> all four in [0, 1] for the sinusoidal encoding."""
    out = vec.clone().float()
    out[:, GAMMA_INDEX] = (out[:, GAMMA_INDEX] + 1.0) / 2.0
    return out


class WorldModel(nn.Module):
    def __init__(self, config: WorldModelConfig | None = None) -> None:
        super().__init__()
        self.config = config or WorldModelConfig()
        self.unet = ConditionalUNet(self.config.unet_config())

    def condition(self, action: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        parts = [_normalise(action)]
        if self.config.condition_on_state:
            if state is None:
                raise ValueError("this world model is conditioned on the state; pass state=")
            parts.append(_normalise(state))
        return torch.cat(parts, dim=1)

    def forward(
        self, image: torch.Tensor, action: torch.Tensor, state: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Predicted next image (B, 3, h, w) in [-1, 1]-ish for ``image`` in [-1, 1]."""
        out = self.unet(image, self.condition(action, state))
        return image + out if self.config.residual else out

    @torch.no_grad()
    def predict(
        self, image: torch.Tensor, action: torch.Tensor, state: torch.Tensor | None = None
    ) -> torch.Tensor:
        return self(image, action, state).clamp(-1.0, 1.0)

    def loss(
        self,
        image: torch.Tensor,
        action: torch.Tensor,
        state: torch.Tensor,
        next_image: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """MSE between ``s'`` and ``U_theta(s, a)``, with the paired crop when ``crop_scale`` is set and dough
        pixels weighted by ``1 + dough_weight`` (normalised by the mean weight, so it stays an average error)."""
        frames = torch.stack([image, next_image], dim=1)
        valid = torch.ones(len(image), 1, dtype=torch.bool, device=image.device)
        return self.unrolled_loss(frames, action[:, None], state[:, None], valid, generator)

    def unrolled_loss(
        self,
        frames: torch.Tensor,
        actions: torch.Tensor,
        states: torch.Tensor,
        valid: torch.Tensor,
        generator: torch.Generator | None = None,
        detach: bool = False,
    ) -> torch.Tensor:
        """Multi-step loss: from the true ``frames[:, 0]`` predict ``k`` steps with the true ``actions`` /
        ``states`` (B, k, 4), each prediction (clamped, as in a rollout) being the next input, and average the
        (dough-weighted) squared error of every predicted step against ``frames[:, 1:]`` (B, k + 1, 3, h, w).

        ``valid`` (B, k) masks steps past the end of a window's episode. ``detach=True`` is the push-forward
        trick (no gradient through earlier steps: each step learns to correct its own input); ``False``
        backpropagates through the whole unroll. With k = 1 this is the one-step loss of Eq. 5.2.
        """
        b, k = actions.shape[:2]
        if frames.shape[:2] != (b, k + 1) or valid.shape != (b, k):
            raise ValueError(
                f"unrolled_loss needs frames (B, k+1, ...) and valid (B, k) for actions (B, k, 4): got "
                f"frames {tuple(frames.shape[:2])}, valid {tuple(valid.shape)}, actions {tuple(actions.shape)}"
            )
        if not bool(valid[:, 0].all()):
            raise ValueError("every window needs a valid first step")
        if self.config.crop_scale is not None:
            # one window per sample for all its steps, so magnification stays consistent along the unroll
            cropped, p = random_resized_crop_batch(list(frames.unbind(1)), self.config.crop_scale, generator)
            frames = torch.stack(cropped, dim=1)
            actions, states = actions.clone(), states.clone()
            for vec in (actions, states):
                vec[..., 0] = (vec[..., 0] - p[:, None, 0]) / p[:, None, 2]
                vec[..., 1] = (vec[..., 1] - p[:, None, 1]) / p[:, None, 2]
        x = frames[:, 0]
        num = den = frames.new_zeros(())
        for j in range(k):
            pred = self(x, actions[:, j], states[:, j])
            weight = self._weights(frames[:, j], frames[:, j + 1]) * valid[:, j, None, None, None]
            num = num + ((pred - frames[:, j + 1]).pow(2) * weight).sum()
            den = den + weight.sum() * pred.shape[1]
            x = pred.clamp(-1.0, 1.0)
            if detach:
                x = x.detach()
        return num / den

    @torch.no_grad()
    def _weights(self, image: torch.Tensor, next_image: torch.Tensor) -> torch.Tensor:
        """(B, 1, h, w) per-pixel loss weights: ``1 + dough_weight`` on the (dilated) dough of s and s'."""
        if self.config.dough_weight <= 0:
            return torch.ones_like(image[:, :1])
        dough = torch.maximum(dough_masks(image), dough_masks(next_image))
        if self.config.dough_dilate > 0:
            d = self.config.dough_dilate
            dough = F.max_pool2d(dough, kernel_size=2 * d + 1, stride=1, padding=d)
        return 1.0 + self.config.dough_weight * dough
