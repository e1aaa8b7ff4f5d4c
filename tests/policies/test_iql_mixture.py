"""The actor's mixture head (``actor_components`` > 1): its likelihood, its modes, checkpoints and the dough path."""

from __future__ import annotations

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy
from torch import distributions as D

from lerobot_dough.constants import GAMMA_INDEX, OBS_GOAL, OBS_IMAGE, OBS_STATE
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy


def _point_mass_policy(root, **kwargs) -> IQLPolicy:
    meta = LeRobotDataset(repo_id="test/point_mass", root=root).meta
    return make_policy(IQLConfig(device="cpu", **kwargs), ds_meta=meta)


@pytest.mark.parametrize(
    "kwargs", [{"actor_components": 0}, {"actor_components": 3, "policy_extraction": "ddpg_bc"}]
)
def test_bad_mixture_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match="actor_components"):
        IQLConfig(device="cpu", **kwargs)


def test_one_component_keeps_the_gaussian_checkpoint_layout(point_mass_root):
    actor = _point_mass_policy(point_mass_root).actor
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


def test_mixture_log_prob_is_the_mixture_density(point_mass_root):
    torch.manual_seed(0)
    actor = _point_mass_policy(point_mass_root, actor_components=3).actor
    with torch.no_grad():
        actor.log_std.copy_(torch.randn(3, 2) * 0.5)
    obs, action = {OBS_STATE: torch.randn(16, 2)}, torch.rand(16, 2) * 2 - 1
    means, stds, log_weights, _ = actor.components(obs)
    reference = D.MixtureSameFamily(
        D.Categorical(logits=log_weights), D.Independent(D.Normal(means, stds.expand_as(means)), 1)
    )
    logp, deterministic = actor.log_prob(obs, action)
    torch.testing.assert_close(logp, reference.log_prob(action), rtol=1e-5, atol=1e-5)
    likeliest = log_weights.argmax(-1)
    torch.testing.assert_close(deterministic, means[torch.arange(16), likeliest])
    torch.testing.assert_close(actor.act(obs), deterministic)


def _fit_bimodal(root, components: int, steps: int = 400) -> torch.Tensor:
    """Clone data where every state is followed by one of two steps, (0.8, 0) or (0, 0.8), half each."""
    torch.manual_seed(0)
    actor = _point_mass_policy(root, actor_components=components).actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=3e-3)
    for _ in range(steps):
        obs = {OBS_STATE: torch.randn(128, 2)}
        first = torch.rand(128, 1) < 0.5
        action = torch.where(first, torch.tensor([0.8, 0.0]), torch.tensor([0.0, 0.8]))
        loss = -actor.log_prob(obs, action)[0].mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        return actor.act({OBS_STATE: torch.randn(256, 2)})


def test_one_gaussian_averages_two_steps_and_the_mixture_keeps_them(point_mass_root):
    single = _fit_bimodal(point_mass_root, components=1)
    torch.testing.assert_close(single.mean(0), torch.tensor([0.4, 0.4]), atol=0.1, rtol=0)
    mixture = _fit_bimodal(point_mass_root, components=2)
    to_modes = torch.cdist(mixture, torch.tensor([[0.8, 0.0], [0.0, 0.8]]))
    assert to_modes.min(1).values.max() < 0.15, "every action is one of the data's two steps"


def test_dough_mixture_checkpoint_round_trip(dough_like_root, tmp_path):
    meta = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root).meta
    policy = make_policy(IQLConfig(device="cpu", actor_components=4), ds_meta=meta)
    frame = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root)[3]
    obs = {k: frame[k][None] for k in (OBS_IMAGE, OBS_STATE, OBS_GOAL)}
    policy.eval()
    action = policy.select_action(obs)
    assert action.shape == (1, 4) and action[0, GAMMA_INDEX].item() in (-1.0, 0.0, 1.0)
    policy.save_pretrained(tmp_path)
    loaded = IQLPolicy.from_pretrained(tmp_path)
    assert loaded.config.actor_components == 4
    loaded.eval()
    torch.testing.assert_close(loaded.select_action(obs), action)
