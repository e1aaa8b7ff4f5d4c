"""Holding still: the execution deadband (``deadband``) and the actor's hold head (``hold_head``): their
settings, the hold head's hurdle likelihood, what each acts on, checkpoints."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy

from lerobot_dough.constants import ACTION, GAMMA_INDEX, OBS_GOAL, OBS_IMAGE, OBS_STATE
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


def test_hold_head_with_ddpg_bc_is_refused():
    with pytest.raises(ValueError, match="hold head"):
        IQLConfig(device="cpu", hold_head=True, policy_extraction="ddpg_bc")


def test_hold_head_needs_relative_dough_actions(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    with pytest.raises(ValueError, match=r"hold_head.*relative dough actions"):
        make_policy(IQLConfig(device="cpu", hold_head=True), ds_meta=meta)
    with pytest.raises(ValueError, match="relative_actions=False"):
        _state_only_policy(hold_head=True, relative_actions=False)


def test_hold_head_log_prob_is_the_hurdle_likelihood():
    torch.manual_seed(0)
    actor = _state_only_policy(hold_head=True).actor
    obs = {OBS_STATE: torch.randn(8, 4)}
    action = torch.rand(8, 4) * 2 - 1
    action[:, GAMMA_INDEX] = torch.tensor([0.0, 0, 0, 0, 1, -1, 0, 1])
    action[:4] = 0.0  # rows 0-3 hold; rows 4-5 move only in gamma; rows 6-7 move
    action[4:6, [0, 1, 3]] = 0.0
    logp, deterministic = actor.log_prob(obs, action)

    h = actor.body(actor.encoder(obs))
    hold_logit = actor.hold(h).squeeze(-1)
    mean, std, _, logits = actor.components(obs)
    cont = action[:, [0, 1, 3]]
    gaussian = torch.distributions.Normal(mean, std).log_prob(cont).sum(-1)
    gamma = F.log_softmax(logits, -1)[torch.arange(8), (action[:, GAMMA_INDEX] + 1).long()]
    expected = torch.cat(
        [F.logsigmoid(hold_logit[:4]), F.logsigmoid(-hold_logit[4:]) + (gaussian + gamma)[4:]]
    )
    torch.testing.assert_close(logp, expected, rtol=1e-5, atol=1e-5)
    assert actor.is_hold(action).tolist() == [True] * 4 + [False] * 4
    torch.testing.assert_close(actor.act(obs), deterministic)


def _fit_hold_or_move(hold_share: float, hold_head: bool, steps: int = 300) -> torch.Tensor:
    """Clone data where every state holds still with probability ``hold_share`` and else steps by MOVE."""
    torch.manual_seed(0)
    actor = _state_only_policy(hold_head=hold_head).actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=3e-3)
    for _ in range(steps):
        obs = {OBS_STATE: torch.randn(128, 4)}
        hold = torch.rand(128, 1) < hold_share
        action = torch.where(hold, torch.zeros(4), MOVE)
        loss = -actor.log_prob(obs, action)[0].mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        return actor.act({OBS_STATE: torch.randn(256, 4)})


def test_one_gaussian_creeps_where_the_hold_head_holds():
    # Holds are likelier: one Gaussian's mean is a small step (0.7 x MOVE) where the data never moves so
    # little; the hold head acts on the zero step, exactly.
    creep = _fit_hold_or_move(0.7, hold_head=False)
    torch.testing.assert_close(creep.mean(0), 0.3 * MOVE, atol=0.05, rtol=0)
    held = _fit_hold_or_move(0.7, hold_head=True)
    assert torch.equal(held, torch.zeros_like(held))
    # Moves are likelier: the hold head acts on the move itself, not on the average of a hold and a move.
    moved = _fit_hold_or_move(0.3, hold_head=True)
    torch.testing.assert_close(moved.mean(0), MOVE, atol=0.02, rtol=0)
    blend = 0.7 * MOVE  # what one Gaussian acts on with these data
    assert (moved - MOVE).abs().max() < (MOVE - blend).abs().max()


def test_hold_head_checkpoint_round_trip(dough_like_root, tmp_path):
    meta = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root).meta
    policy = make_policy(IQLConfig(device="cpu", hold_head=True), ds_meta=meta)
    assert "actor.hold.weight" in policy.state_dict()
    with torch.no_grad():  # make the first frame a hold, so both branches of the action are checked
        policy.actor.hold.bias.fill_(50.0)
    frames = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root)
    obs = {k: torch.stack([frames[i][k] for i in (0, 3)]) for k in (OBS_IMAGE, OBS_STATE, OBS_GOAL)}
    policy.eval()
    held = policy.select_action(obs)
    assert torch.equal(held, torch.zeros_like(held))
    policy.save_pretrained(tmp_path)
    loaded = IQLPolicy.from_pretrained(tmp_path)
    assert loaded.config.hold_head
    loaded.eval()
    torch.testing.assert_close(loaded.select_action(obs), held)
    with torch.no_grad():
        loaded.actor.hold.bias.fill_(-50.0)
    moved = loaded.select_action(obs)
    assert moved.abs().sum() > 0 and moved[:, GAMMA_INDEX].abs().le(1).all()
