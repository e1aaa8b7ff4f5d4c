"""U_theta / U_psi checkpoints: safetensors + JSON round trips."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from lerobot_dough.augment.checkpoints import (
    DIFFUSION_FILE,
    WORLD_MODEL_FILE,
    load_diffusion,
    load_model,
    load_world_model,
    save_model,
)
from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

from .conftest import TINY


def _trained_like(model: torch.nn.Module) -> torch.nn.Module:
    """Random weights everywhere (a fresh model's zero-initialised layers would hide a missing tensor)."""
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * 0.1)
    return model.eval()


def _models() -> tuple[WorldModel, ReprojectionModel]:
    world = WorldModel(WorldModelConfig(**TINY, crop_scale=(0.8, 1.0), dough_weight=2.0, residual=False))
    diffusion = ReprojectionModel(DiffusionConfig(**TINY, num_train_timesteps=50))
    return _trained_like(world), _trained_like(diffusion)  # type: ignore[return-value]


def _outputs(world: WorldModel, diffusion: ReprojectionModel) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    x, a = torch.rand(2, 3, 32, 32, generator=gen) * 2 - 1, torch.rand(2, 4, generator=gen)
    with torch.no_grad():
        return world(x, a, a), diffusion(x, torch.tensor([3, 40]))


def test_safetensors_and_json_round_trip_gives_the_same_outputs(tmp_path: Path) -> None:
    world, diffusion = _models()
    save_model(world, tmp_path / WORLD_MODEL_FILE)
    save_model(diffusion, tmp_path / DIFFUSION_FILE)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "diffusion.json",
        "diffusion.safetensors",
        "world_model.json",
        "world_model.safetensors",
    ]
    header = json.loads((tmp_path / "world_model.json").read_text())
    assert header["kind"] == "world_model" and header["config"]["crop_scale"] == [0.8, 1.0]
    world_back, diffusion_back = load_world_model(tmp_path), load_diffusion(tmp_path)
    assert world_back.config == world.config and diffusion_back.config == diffusion.config
    for got, want in zip(_outputs(world_back, diffusion_back), _outputs(world, diffusion), strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    # the config file names the model: a world model is not loaded as a diffusion model
    with pytest.raises(ValueError, match="not a 'diffusion' one"):
        load_model(tmp_path / WORLD_MODEL_FILE, "diffusion")
    (tmp_path / "diffusion.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"missing .*diffusion\.json"):
        load_diffusion(tmp_path)
    assert load_diffusion(tmp_path / "none") is None
    with pytest.raises(FileNotFoundError, match=r"--reproject=all needs diffusion\.safetensors"):
        load_diffusion(tmp_path / "none", required_by="--reproject=all")
