"""U-Net family, U_theta and U_psi: shapes, parameter counts, training, DDPM re-projection via diffusers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from diffusers import DDPMScheduler
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.episodes import iter_episodes
from lerobot_dough.augment.train_models import TransitionSet
from lerobot_dough.augment.unet import ConditionalUNet, UNetConfig, count_parameters
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

from .conftest import TINY


def test_default_sizes_match_the_thesis() -> None:
    world, diffusion = WorldModel(), ReprojectionModel()
    assert 3.5e6 <= count_parameters(world) <= 4.5e6  # "around 4M"
    assert 1.7e6 <= count_parameters(diffusion) <= 2.3e6  # "around 2M"
    assert diffusion.scheduler.config.num_train_timesteps == 200
    assert diffusion.scheduler.alphas_cumprod[-1] < 1e-3  # T = 200 still ends in (almost) pure noise


def test_unet_shapes_and_conditioning() -> None:
    torch.manual_seed(0)
    net = ConditionalUNet(UNetConfig(cond_dim=2, base_channels=8, channel_mults=(1, 2, 2)))
    x = torch.randn(3, 3, 32, 32)
    assert net(x, torch.rand(3, 2)).shape == (3, 3, 32, 32)
    for p in net.parameters():  # give the zero-initialised conditioning a say
        torch.nn.init.normal_(p, std=0.05)
    a, b = net(x, torch.zeros(3, 2)), net(x, torch.ones(3, 2))
    assert not torch.allclose(a, b)  # the conditioning scales the feature maps
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 3, 30, 30), torch.rand(1, 2))
    with pytest.raises(ValueError, match="conditioning"):
        net(x, torch.rand(3, 5))


def test_world_model_is_identity_at_init_when_residual() -> None:
    world = WorldModel(WorldModelConfig(**TINY))
    torch.nn.init.zeros_(world.unet.out[-1].weight)
    torch.nn.init.zeros_(world.unet.out[-1].bias)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    torch.testing.assert_close(world(x, torch.rand(2, 4), torch.rand(2, 4)), x)


@pytest.mark.parametrize("crop", [None, (0.7, 1.0)])
def test_training_reduces_the_dynamics_loss(toy_root, crop) -> None:
    torch.manual_seed(0)
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    data = TransitionSet.from_episodes(eps, 32)
    world = WorldModel(WorldModelConfig(**TINY, crop_scale=crop))
    opt = torch.optim.Adam(world.parameters(), lr=3e-3)
    idx = torch.arange(len(data))
    s, a, st, s2 = data.batch(idx, torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        before = float(world.loss(s, a, st, s2))
    for _ in range(60):
        loss = world.loss(s, a, st, s2, generator=gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = float(world.loss(s, a, st, s2))
    assert after < 0.6 * before


def test_training_reduces_the_diffusion_loss(toy_root) -> None:
    torch.manual_seed(0)
    eps = list(iter_episodes(LeRobotDataset("local/toy", root=toy_root)))
    images = TransitionSet.from_episodes(eps, 32).frames(torch.arange(15), torch.device("cpu"))
    model = ReprojectionModel(DiffusionConfig(**TINY))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def evaluate() -> float:
        with torch.no_grad():
            return float(
                np.mean([float(model.loss(images, torch.Generator().manual_seed(i))) for i in range(4)])
            )

    before = evaluate()
    gen = torch.Generator().manual_seed(1)
    for _ in range(80):
        loss = model.loss(images, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert evaluate() < 0.7 * before


def test_reprojection_runs_k_reverse_steps_with_diffusers(monkeypatch) -> None:
    model = ReprojectionModel(DiffusionConfig(**TINY))
    calls: list[int] = []
    real_step = DDPMScheduler.step

    def spy(self, model_output, timestep, sample, **kw):
        calls.append(int(timestep))
        return real_step(self, model_output, timestep, sample, **kw)

    monkeypatch.setattr(DDPMScheduler, "step", spy)
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    out = model.reproject(x, k=7, generator=torch.Generator().manual_seed(0))
    assert calls == [6, 5, 4, 3, 2, 1, 0]
    assert out.shape == x.shape and out.abs().max() <= 1.0
    # mask-preserving guidance: masked pixels end exactly as the input
    keep = torch.zeros(2, 1, 32, 32)
    keep[:, :, 8:20, 4:30] = 1.0
    guided = model.reproject(x, k=5, generator=torch.Generator().manual_seed(0), keep_mask=keep)
    torch.testing.assert_close(guided[:, :, 8:20, 4:30], x[:, :, 8:20, 4:30])
    assert not torch.allclose(guided, x)
    with pytest.raises(ValueError, match="K"):
        model.reproject(x, k=500)


def test_checkpoints_round_trip(tmp_path) -> None:
    world = WorldModel(WorldModelConfig(**TINY, crop_scale=(0.8, 1.0)))
    torch.save(world.checkpoint(), tmp_path / "w.pt")
    back = WorldModel.from_checkpoint(torch.load(tmp_path / "w.pt", weights_only=False))
    assert back.config == world.config
    with pytest.raises(ValueError, match="not a diffusion"):
        ReprojectionModel.from_checkpoint(world.checkpoint())
