"""U_psi: unconditional DDPM on the dataset's states, used to re-project predicted images (thesis 2.5, 5.2.2).

The network is the same conditional U-Net family, conditioned on the diffusion time step (~2M parameters at the
default width). Schedule, forward noising and reverse steps are diffusers' ``DDPMScheduler`` (``add_noise``,
``set_timesteps``, ``step``), with ``T = 200``. The betas are DDPM's linear 1e-4..0.02 schedule *scaled by
1000 / T*, so that T = 200 steps reach the same end point (alpha_bar_T ~ 0) as DDPM's 1000 steps: the thesis's
"5x fewer steps" without leaving the last time steps half-noised.

Re-projection (Algorithm 1 lines 5-8) forward-diffuses an image to step K (default 20) and runs the K reverse
steps. ``keep_mask`` adds mask-preserving guidance (RePaint-style): after every reverse step the pixels under the
mask are replaced by the *input* noised to the current level, so they end exactly as the input while the rest of
the image is re-projected consistently around them. Passing the dough mask keeps the dough as U_theta predicted
it (no dents vanishing without cause, no shape drift from the unconditional prior) while the robot and the
background regain their sharp, in-distribution look.

The thesis trained U_psi on random-resize-cropped images, which shifted its learned distribution towards
magnified scenes and magnified every re-projected frame a little (7.2, 8.1). Crops are therefore off by default
here (``crop_scale=None``); ``DiffusionConfig.crop_scale`` exists to reproduce that failure.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler
from torch import nn

from lerobot_dough.augment.imaging import random_resized_crop_batch
from lerobot_dough.augment.unet import ConditionalUNet, UNetConfig


@dataclass
class DiffusionConfig:
    image_size: int = 128
    base_channels: int = 26
    channel_mults: tuple[int, ...] = (1, 2, 4, 4)
    blocks_per_level: int = 1
    num_train_timesteps: int = 200
    beta_start: float = 1e-4
    beta_end: float = 0.02
    #: random-resize-crop regularisation of the training images (thesis: on; causes magnification, so off)
    crop_scale: tuple[float, float] | None = None

    def unet_config(self) -> UNetConfig:
        return UNetConfig(
            cond_dim=1,
            base_channels=self.base_channels,
            channel_mults=tuple(self.channel_mults),
            blocks_per_level=self.blocks_per_level,
            cond_scale=1.0,
        )

    def scheduler(self) -> DDPMScheduler:
        scale = 1000.0 / self.num_train_timesteps
        return DDPMScheduler(
            num_train_timesteps=self.num_train_timesteps,
            beta_schedule="linear",
            beta_start=self.beta_start * scale,
            beta_end=min(self.beta_end * scale, 0.999),
            clip_sample=True,  # clamp the predicted x_0 to the image range at every step
            prediction_type="epsilon",
        )


class ReprojectionModel(nn.Module):
    def __init__(self, config: DiffusionConfig | None = None) -> None:
        super().__init__()
        self.config = config or DiffusionConfig()
        self.unet = ConditionalUNet(self.config.unet_config())
        self.scheduler = self.config.scheduler()

    def forward(self, noisy: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """Predicted noise epsilon for ``noisy`` at integer ``timesteps`` (B,)."""
        return self.unet(noisy, timesteps.float().reshape(-1, 1))

    def loss(self, images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Eq. 2.12: MSE between the added noise and the predicted noise at a uniformly drawn time step."""
        if self.config.crop_scale is not None:
            (images,), _ = random_resized_crop_batch([images], self.config.crop_scale, generator)
        b = images.shape[0]
        t = torch.randint(0, self.config.num_train_timesteps, (b,), generator=generator).to(images.device)
        noise = torch.randn(images.shape, generator=generator).to(images.device, images.dtype)
        noisy = self.scheduler.add_noise(images, noise, t)
        return F.mse_loss(self(noisy, t), noise)

    @torch.no_grad()
    def reproject(
        self,
        images: torch.Tensor,
        k: int = 20,
        generator: torch.Generator | None = None,
        keep_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Forward-diffuse ``images`` (B, 3, h, w) in [-1, 1] to step ``k`` and denoise it in ``k`` steps.

        ``keep_mask`` (B, 1, h, w) in [0, 1]: pixels that must end as in ``images`` (see the module docstring).
        """
        big_t = self.config.num_train_timesteps
        if not (0 <= k <= big_t):
            raise ValueError(f"re-projection steps K must be in [0, {big_t}], got {k}")
        if k == 0:
            return images.clamp(-1.0, 1.0)
        scheduler = self.config.scheduler()  # own instance: set_timesteps mutates state
        scheduler.set_timesteps(big_t, device=images.device)
        steps = [int(t) for t in scheduler.timesteps if int(t) < k]  # k-1, ..., 0
        source = images.clamp(-1.0, 1.0)

        def noised(level: int) -> torch.Tensor:
            noise = torch.randn(source.shape, generator=generator).to(source.device, source.dtype)
            return scheduler.add_noise(
                source, noise, torch.full((source.shape[0],), level, device=source.device)
            )

        x = noised(steps[0])
        for i, t in enumerate(steps):
            eps = self(x, torch.full((x.shape[0],), t, device=x.device))
            x = scheduler.step(eps.float(), t, x, generator=generator).prev_sample.to(source.dtype)
            if keep_mask is not None:
                known = source if i == len(steps) - 1 else noised(steps[i + 1])
                x = keep_mask * known + (1.0 - keep_mask) * x
        return x.clamp(-1.0, 1.0)
