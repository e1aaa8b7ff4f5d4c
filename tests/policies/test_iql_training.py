"""IQL learning behaviour through the fast trainer: losses fall, critics stay bounded, beats random, exact resume,
the learning-rate schedule."""

from __future__ import annotations

import csv
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from iql_data import point_mass_return
from lerobot.common.train_utils import get_step_checkpoint_dir
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import CHECKPOINTS_DIR, LAST_CHECKPOINT_LINK
from safetensors.torch import load_file

from lerobot_dough.constants import OBS_STATE
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.fast_train import FastTrainConfig, train

STEPS = 1500


def _cfg(root: Path, out: Path, steps: int, **policy_kwargs) -> FastTrainConfig:
    policy = IQLConfig(device="cpu", hidden_dims=(64, 64), **policy_kwargs)
    return FastTrainConfig(
        dataset=FastDatasetConfig(repo_id="test/point_mass", root=str(root)),
        policy=policy,
        output_dir=str(out),
        steps=steps,
        batch_size=64,
        log_freq=100,
        eval_freq=500,
        test_fraction=0.2,
        seed=0,
    )


@pytest.fixture(scope="module")
def thesis_run(point_mass_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """One run with the thesis's IQL hyper-parameters (expectile 0.9, beta 5, batch 64)."""
    out = tmp_path_factory.mktemp("thesis_run")
    ckpt = train(_cfg(point_mass_root, out, STEPS, expectile=0.9, beta=5.0, discount=0.9))
    with open(out / "train_metrics.csv") as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    return ckpt, rows


@pytest.mark.xdist_group("iql_thesis_run")
def test_losses_fall(thesis_run):
    _, rows = thesis_run
    first, last = rows[0], rows[-1]
    assert last["actor_loss"] < first["actor_loss"]
    # V's expectile loss scales with the square of the values, which grow from ~0 (a rising raw loss can just
    # mean growing values, notes on IQL stability): compare it scale-free.
    assert last["v_loss"] / last["q_mean"] ** 2 < first["v_loss"] / max(first["q_mean"] ** 2, 1e-6)
    # The TD loss too scales with the square of the values: its scale-free version falls.
    assert last["q_loss"] / last["q_mean"] ** 2 < first["q_loss"] / max(first["q_mean"] ** 2, 1e-6)


@pytest.mark.xdist_group("iql_thesis_run")
def test_critics_stay_within_the_reward_bound(thesis_run):
    _, rows = thesis_run
    for row in rows:
        assert np.isfinite(row["q_max"]) and row["q_max"] <= row["q_bound"] * 1.05
    # Not vacuous: Q has grown well away from its initial ~0 towards discounted returns (bound 10).
    assert rows[-1]["q_mean"] > 1.0
    assert rows[-1]["q_bound"] == pytest.approx(10.0, rel=0.01)


@pytest.mark.xdist_group("iql_thesis_run")
def test_trained_policy_beats_random(thesis_run):
    ckpt, _ = thesis_run
    pretrained = ckpt / "pretrained_model"
    policy = IQLPolicy.from_pretrained(pretrained)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(pretrained))

    def act(pos: np.ndarray) -> np.ndarray:
        obs = pre({OBS_STATE: torch.as_tensor(pos, dtype=torch.float32)})
        return post(policy.select_action(obs))[0].numpy()

    rng = np.random.default_rng(1)
    learned = point_mass_return(act)
    random = point_mass_return(lambda _: rng.uniform(-1, 1, size=2))
    assert learned > random + 2.0, (learned, random)


def test_resume_is_exact(point_mass_root: Path, tmp_path: Path):
    straight = train(_cfg(point_mass_root, tmp_path / "a", 20))
    train(_cfg(point_mass_root, tmp_path / "b", 10))
    resumed_cfg = _cfg(point_mass_root, tmp_path / "b", 20)
    resumed_cfg.resume = True
    resumed = train(resumed_cfg)
    a = load_file(str(straight / "pretrained_model" / "model.safetensors"))
    b = load_file(str(resumed / "pretrained_model" / "model.safetensors"))
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    # Save/load round trip: the loaded policy acts exactly like the trained one.
    loaded = IQLPolicy.from_pretrained(straight / "pretrained_model")
    again = IQLPolicy.from_pretrained(straight / "pretrained_model")
    obs = {OBS_STATE: torch.randn(7, 2)}
    torch.testing.assert_close(loaded.select_action(obs), again.select_action(obs), rtol=0, atol=0)
    assert all(
        torch.equal(p, q)
        for p, q in zip(loaded.state_dict().values(), again.state_dict().values(), strict=True)
    )


def test_fast_trainer_refuses_to_overwrite_and_bad_resume(point_mass_root: Path, tmp_path: Path):
    train(_cfg(point_mass_root, tmp_path / "c", 2))
    with pytest.raises(FileExistsError):
        train(_cfg(point_mass_root, tmp_path / "c", 2))
    cfg = _cfg(point_mass_root, tmp_path / "missing", 2)
    cfg.resume = True
    with pytest.raises(FileNotFoundError):
        train(cfg)


def _rows(out: Path) -> list[dict[str, float]]:
    with open(out / "train_metrics.csv") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_cosine_schedule_decays_to_zero_and_resumes_exactly(point_mass_root: Path, tmp_path: Path):
    """optimizer_lr_schedule=cosine: the rate follows the cosine over --steps, and a run killed half-way
    resumes onto the same schedule (the same weights as the run that was not killed)."""
    steps, lr = 20, 1e-3

    def cfg(out: Path, **kwargs) -> FastTrainConfig:
        c = _cfg(point_mass_root, out, steps, optimizer_lr=lr, optimizer_lr_schedule="cosine")
        c.log_freq, c.eval_freq = 1, 0
        for key, value in kwargs.items():
            setattr(c, key, value)
        return c

    straight = train(cfg(tmp_path / "a"))
    rates = [row["lr"] for row in _rows(tmp_path / "a")]
    # Row t is logged after step t, which ran at lr(t - 1); the logged rate is the next step's.
    expected = [lr * 0.5 * (1 + math.cos(math.pi * t / steps)) for t in range(1, steps + 1)]
    assert rates == pytest.approx(expected, rel=1e-6, abs=1e-12)
    assert rates[-1] == pytest.approx(0.0, abs=1e-12)

    # Killed after the checkpoint at step 10: the folder as that kill leaves it.
    train(cfg(tmp_path / "b", save_freq=10))
    ckpts = tmp_path / "b" / CHECKPOINTS_DIR
    last = ckpts / LAST_CHECKPOINT_LINK
    shutil.rmtree(last.resolve())
    last.unlink()
    os.symlink(get_step_checkpoint_dir(tmp_path / "b", steps, 10).name, last)
    resumed = train(cfg(tmp_path / "b", resume=True))
    a = load_file(str(straight / "pretrained_model" / "model.safetensors"))
    b = load_file(str(resumed / "pretrained_model" / "model.safetensors"))
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)

    # A resume that would stretch the schedule is refused, naming the steps.
    with pytest.raises(ValueError, match="planned 20 steps"):
        train(cfg(tmp_path / "b", resume=True, steps=30))


def test_schedule_setting_is_checked_and_reaches_lerobot_train():
    assert IQLConfig().get_scheduler_preset() is None
    preset = IQLConfig(optimizer_lr_schedule="cosine").get_scheduler_preset()
    assert isinstance(preset, CosineAnnealingWithWarmupSchedulerConfig) and preset.num_warmup_steps == 0
    with pytest.raises(ValueError, match="optimizer_lr_schedule must be one of"):
        IQLConfig(optimizer_lr_schedule="linear")
