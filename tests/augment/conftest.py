"""Small datasets and models for the augmentation tests (made here, never downloaded)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from lerobot_dough.augment.checkpoints import DIFFUSION_FILE, WORLD_MODEL_FILE, save_model
from lerobot_dough.augment.diffusion import DiffusionConfig, ReprojectionModel
from lerobot_dough.augment.world_model import WorldModel, WorldModelConfig

from .toy import make_toy_dataset

TINY = {"image_size": 32, "base_channels": 8, "channel_mults": (1, 2)}


@pytest.fixture(scope="session")
def toy_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 episodes x 4 transitions of the toy cell, 32 px, written by the package's DoughRecorder."""
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "src", episodes=3, steps=4, size=32)


@pytest.fixture
def tiny_models(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    d = tmp_path / "models"
    d.mkdir()
    save_model(WorldModel(WorldModelConfig(**TINY)), d / WORLD_MODEL_FILE)
    save_model(ReprojectionModel(DiffusionConfig(**TINY)), d / DIFFUSION_FILE)
    return d
