"""Contrastive pre-training: the loss falls, the encoder loads into IQL (frozen or fine-tuned)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy
from safetensors.torch import load_file

from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.pretrain import PretrainConfig, nt_xent, pretrain, triplet


def test_contrastive_losses_prefer_matching_views():
    z = torch.randn(8, 8)
    assert nt_xent(z, z + 0.01 * torch.randn(8, 8), 0.5) < nt_xent(z, torch.randn(8, 8), 0.5)
    assert triplet(z, z, 1.0) < triplet(z, torch.randn(8, 8), 1.0)


@pytest.mark.parametrize("loss", ["ntxent", "triplet"])
def test_pretrain_reduces_loss_and_loads_into_iql(dough_like_root: Path, tmp_path: Path, loss: str):
    out = tmp_path / "pretrain"
    cfg = PretrainConfig(
        dataset=FastDatasetConfig(repo_id="test/dough_like", root=str(dough_like_root)),
        output_dir=str(out),
        epochs=8,
        batch_size=8,
        loss=loss,
        device="cpu",
        seed=0,
    )
    weights = pretrain(cfg)
    with open(out / "loss.csv") as f:
        curve = [float(r["loss"]) for r in csv.DictReader(f)]
    assert len(curve) == 8 and (out / "loss.png").stat().st_size > 0
    assert min(curve[-3:]) < curve[0]

    meta = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root).meta
    policy_cfg = IQLConfig(device="cpu", pretrained_encoder_path=str(weights), freeze_encoder=True)
    policy = make_policy(policy_cfg, ds_meta=meta)
    state = load_file(str(weights))
    assert not any(k.startswith("projection") for k in state)  # the projection head is discarded
    for net in (policy.actor, policy.q1, policy.value, policy.q2_target):
        for key, value in net.encoder.image_encoder.state_dict().items():
            torch.testing.assert_close(value, state[key])
    frozen = {id(p) for p in policy.actor.encoder.image_encoder.parameters()}
    assert not frozen & {id(p) for p in policy.get_optim_params()}

    # A checkpoint carries the encoder: it loads without the pre-training file.
    policy.save_pretrained(tmp_path / "ckpt")
    shutil.rmtree(out)
    loaded = IQLPolicy.from_pretrained(tmp_path / "ckpt")
    for key, value in loaded.actor.encoder.image_encoder.state_dict().items():
        torch.testing.assert_close(value, state[key])


def test_pretrain_bad_input(point_mass_root: Path, tmp_path: Path):
    with pytest.raises(ValueError, match="loss"):
        pretrain(PretrainConfig(loss="cosine", output_dir=str(tmp_path)))
    cfg = PretrainConfig(
        dataset=FastDatasetConfig(repo_id="test/point_mass", root=str(point_mass_root)),
        output_dir=str(tmp_path),
    )
    with pytest.raises(KeyError, match="image"):
        pretrain(cfg)
    missing = IQLConfig(device="cpu", pretrained_encoder_path=str(tmp_path / "nope.safetensors"))
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    with pytest.raises(FileNotFoundError):
        make_policy(missing, ds_meta=meta)
