"""Holding still: the execution deadband (``deadband``), its settings, what it acts on, checkpoints; and the
one-Gaussian actor whose averaged small steps it removes."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy

from lerobot_dough.constants import ACTION, OBS_STATE
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy

#: A relative dough step that moves down and opens, orientation kept (gamma's relative step is 0).
MOVE = torch.tensor([0.0, 0.3, 0.0, 0.2])


def _state_only_policy(**kwargs) -> IQLPolicy:
    """A dough-action IQL policy on ``observation.state`` alone: the actor's heads without an image encoder."""
    config = IQLConfig(
        device="cpu",
        dough_actions=True,
        input_features={OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(4,))},
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))},
        **kwargs,
    )
    return IQLPolicy(config)


def test_bad_deadband_is_refused(point_mass_root):
    with pytest.raises(ValueError, match="deadband must lie in"):
        IQLConfig(device="cpu", deadband=-0.1)
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    with pytest.raises(ValueError, match="deadband zeroes small relative steps"):
        make_policy(IQLConfig(device="cpu", deadband=0.02), ds_meta=meta)


def _acting(policy: IQLPolicy, step: list[float], gamma_class: int) -> IQLPolicy:
    """``policy`` with its actor's last layers set to act on the relative ``step`` (x, y, d) and the
    orientation class ``gamma_class`` from every state."""
    with torch.no_grad():
        policy.actor.mean.weight.zero_()
        policy.actor.mean.bias.copy_(torch.atanh(torch.tensor(step)))
        policy.actor.logits.weight.zero_()
        policy.actor.logits.bias.copy_(torch.nn.functional.one_hot(torch.tensor(gamma_class), 3) * 10.0)
    return policy.eval()


def test_deadband_executes_small_steps_as_none():
    obs = {OBS_STATE: torch.randn(3, 4)}
    step = [0.01, 0.3, -0.04]  # x, y, d
    plain = _acting(_state_only_policy(), step, gamma_class=0).select_action(obs)
    torch.testing.assert_close(plain, torch.tensor([0.01, 0.3, -1.0, -0.04]).expand(3, 4))
    banded = _acting(_state_only_policy(deadband=0.05), step, gamma_class=0).select_action(obs)
    # x and d are under 0.05: no step; y moves; the orientation's step is a class and stays.
    torch.testing.assert_close(banded, torch.tensor([0.0, 0.3, -1.0, 0.0]).expand(3, 4))
    # the actor itself (what the training metrics read) is unchanged
    banded_policy = _acting(_state_only_policy(deadband=0.05), step, gamma_class=0)
    torch.testing.assert_close(banded_policy.actor.act(obs), plain)


def test_deadband_survives_a_checkpoint(dough_like_root, tmp_path):
    meta = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root).meta
    make_policy(IQLConfig(device="cpu", deadband=0.02), ds_meta=meta).save_pretrained(tmp_path)
    assert IQLPolicy.from_pretrained(tmp_path).config.deadband == 0.02
    assert "| Deadband | relative steps under 0.02 executed as 0 |" in (tmp_path / "README.md").read_text()


def test_the_actor_is_one_gaussian_and_keeps_its_checkpoint_layout(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    actor = make_policy(IQLConfig(device="cpu"), ds_meta=meta).actor
    shapes = {k: tuple(v.shape) for k, v in actor.state_dict().items() if not k.startswith("encoder")}
    assert shapes == {
        "body.0.0.weight": (256, 2),
        "body.0.0.bias": (256,),
        "body.0.2.weight": (256, 256),
        "body.0.2.bias": (256,),
        "mean.weight": (2, 256),
        "mean.bias": (2,),
        "log_std": (2,),
    }


def _fit_hold_or_move(policy: IQLPolicy, hold_share: float, steps: int = 300) -> IQLPolicy:
    """Clone data where every state holds still with probability ``hold_share`` and else steps by MOVE."""
    actor = policy.actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=3e-3)
    for _ in range(steps):
        obs = {OBS_STATE: torch.randn(128, 4)}
        hold = torch.rand(128, 1) < hold_share
        action = torch.where(hold, torch.zeros(4), MOVE)
        loss = -actor.log_prob(obs, action)[0].mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return policy.eval()


def test_one_gaussian_creeps_where_the_data_holds_and_the_deadband_holds():
    # Holds are likelier: one Gaussian's mean is a small step (0.3 x MOVE) where the data never moves so little.
    torch.manual_seed(0)
    obs = {OBS_STATE: torch.randn(256, 4)}
    plain = _fit_hold_or_move(_state_only_policy(), 0.7)
    with torch.no_grad():
        creep = plain.actor.act(obs)
    torch.testing.assert_close(creep.mean(0), 0.3 * MOVE, atol=0.05, rtol=0)
    assert not (creep == 0).all(1).any()
    # The same fit with a deadband above those steps (0.3 x 0.3 = 0.09) and below MOVE's: the policy holds.
    torch.manual_seed(0)
    obs = {OBS_STATE: torch.randn(256, 4)}
    banded = _fit_hold_or_move(_state_only_policy(deadband=0.15), 0.7)
    held = banded.select_action(obs)
    still = (held == 0).all(1).float().mean()
    assert still > 0.9
