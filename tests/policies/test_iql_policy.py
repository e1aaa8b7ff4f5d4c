"""IQL policy unit behaviour: registration, LeRobot batches, processors, losses' plumbing, bad input."""

from __future__ import annotations

import pytest
import torch
from iql_data import POINT_MASS_HORIZON
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.policies.factory import get_policy_class, make_policy, make_pre_post_processors

from lerobot_dough.actions import to_absolute_action, to_relative_action
from lerobot_dough.constants import ACTION, DONE, GAMMA_INDEX, OBS_GOAL, OBS_IMAGE, OBS_IOU, OBS_STATE, REWARD
from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder, random_shift
from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.replay_buffer import ReplayBuffer


def _dough_setup(root, **cfg_kwargs):
    meta = LeRobotDataset(repo_id="test/dough_like", root=root).meta
    cfg = IQLConfig(device="cpu", **cfg_kwargs)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset(
        repo_id="test/dough_like", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta)
    )
    return policy, pre, post, dataset


def test_registered_and_found_by_lerobot():
    assert "iql" in PreTrainedConfig.get_known_choices()
    assert get_policy_class("iql") is IQLPolicy
    assert IQLConfig().observation_delta_indices == [0, 1]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"expectile": 1.5},
        {"target_update_rate": 0.0},
        {"discount": 1.0},
        {"output_to": "sideways"},
        {"beta": -1},
        {"policy_extraction": "argmax"},
        {"ddpg_bc_alpha": -1.0},
    ],
)
def test_invalid_config_is_rejected(kwargs):
    with pytest.raises(ValueError):
        IQLConfig(device="cpu", **kwargs)


def test_dough_dataset_switches_on_dough_actions(dough_like_root):
    policy, *_ = _dough_setup(dough_like_root)
    cfg = policy.config
    assert cfg.dough_actions and cfg.uses_relative_actions
    assert cfg.normalization_mapping["ACTION"].value == "IDENTITY"
    assert cfg.image_key == OBS_IMAGE and cfg.goal_key == OBS_GOAL
    assert cfg.low_dim_keys == [OBS_STATE]
    assert policy.actor.encoder.image_encoder.feature_dim == 16
    assert policy.actor.logits is not None  # categorical orientation head


def test_lerobot_batch_forward_backward_with_relative_actions(dough_like_root):
    policy, pre, _, dataset = _dough_setup(dough_like_root)
    raw = next(iter(torch.utils.data.DataLoader(dataset, batch_size=8, shuffle=False)))
    assert raw[OBS_IMAGE].shape[1] == 2  # [current, next]
    batch = pre(dict(raw))
    expected = to_relative_action(raw[ACTION], raw[OBS_STATE][:, 0])
    torch.testing.assert_close(batch[ACTION], expected)
    assert set(batch[ACTION][:, GAMMA_INDEX].tolist()) <= {-1.0, 0.0, 1.0}
    loss, logs = policy.forward(batch)
    assert torch.isfinite(loss)
    for key in ("v_loss", "q_loss", "actor_loss", "q_mean", "q_max", "q_bound", "action_mae"):
        assert isinstance(logs[key], float)
    loss.backward()
    grads = [p.grad for p in policy.get_optim_params()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert all(p.grad is None for p in policy.q1_target.parameters())


def test_select_action_postprocessed_to_absolute(dough_like_root):
    policy, pre, post, _ = _dough_setup(dough_like_root)
    frame = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root)[3]
    obs = {k: frame[k] for k in (OBS_IMAGE, OBS_STATE, OBS_GOAL)}
    processed = pre(obs)
    relative = policy.select_action(processed)
    action = post(relative)
    assert action.shape == (1, 4)
    assert action[0, GAMMA_INDEX].item() in (-1.0, 0.0, 1.0)
    torch.testing.assert_close(action, to_absolute_action(relative, frame[OBS_STATE][None]))


def test_state_only_policy_on_generic_actions(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    cfg = IQLConfig(device="cpu")
    policy = make_policy(cfg, ds_meta=meta)
    assert cfg.dough_actions is False and cfg.image_key is None
    assert policy.actor.logits is None
    obs = {OBS_STATE: torch.randn(5, 2)}
    assert policy.select_action(obs).abs().max() <= 1.0


def test_bad_batches_name_the_problem(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    policy = make_policy(IQLConfig(device="cpu"), ds_meta=meta)
    good = {
        OBS_STATE: torch.randn(4, 2, 2),
        ACTION: torch.rand(4, 2),
        REWARD: torch.rand(4, 1),
        DONE: torch.zeros(4, 1, dtype=torch.bool),
    }
    policy.forward(good)
    with pytest.raises(ValueError, match="observation_delta_indices"):
        policy.forward({**good, OBS_STATE: torch.randn(4, 2)})
    with pytest.raises(KeyError, match=r"next\.reward"):
        policy.forward({k: v for k, v in good.items() if k != REWARD})
    with pytest.raises(KeyError, match=OBS_STATE):
        policy.forward({k: v for k, v in good.items() if k != OBS_STATE})


def test_padding_masks_the_bootstrap(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    policy = make_policy(IQLConfig(device="cpu"), ds_meta=meta)
    batch = {
        OBS_STATE: torch.randn(3, 2, 2),
        f"{OBS_STATE}_is_pad": torch.tensor([[False, False], [False, True], [False, False]]),
        ACTION: torch.rand(3, 2),
        REWARD: torch.rand(3, 1),
        DONE: torch.tensor([[False], [False], [True]]),
    }
    *_, done = policy.split_batch(batch)
    assert done.tolist() == [0.0, 1.0, 1.0]
    assert POINT_MASS_HORIZON > 1


def test_target_update_follows_the_documented_convention(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    policy = make_policy(IQLConfig(device="cpu", target_update_rate=0.25), ds_meta=meta)
    with torch.no_grad():
        for p in policy.q1.parameters():
            p.add_(1.0)
    before = [p.clone() for p in policy.q1_target.parameters()]
    policy.update()
    for old, new, online in zip(before, policy.q1_target.parameters(), policy.q1.parameters(), strict=True):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * online)


def test_encoder_shapes_and_goal_conditioning():
    enc = GoalConditionedEncoder((3, 128, 128), goal_dim=128, feature_dim=16)
    torch.nn.init.normal_(enc.film[-1].weight, std=0.5)  # a trained goal MLP
    image = torch.rand(2, 3, 128, 128)
    f1, f2 = enc(image, torch.zeros(2, 128)), enc(image, torch.ones(2, 128))
    assert f1.shape == (2, 16)
    assert not torch.allclose(f1, f2)
    with pytest.raises(ValueError, match="shape"):
        enc(torch.rand(2, 3, 64, 64), torch.zeros(2, 128))
    with pytest.raises(ValueError, match="goal"):
        enc(image)
    shifted = random_shift(image, 4)
    assert shifted.shape == image.shape and not torch.equal(shifted, image)


def test_policy_rejects_non_square_images():
    cfg = IQLConfig(
        device="cpu",
        input_features={OBS_IMAGE: PolicyFeature(FeatureType.VISUAL, (3, 64, 96))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (2,))},
    )
    with pytest.raises(ValueError, match="square"):
        IQLPolicy(cfg)


def test_relative_rewards_in_both_training_paths(dough_like_root):
    """``relative_rewards`` trains on IoU(s_{t+1}) - IoU(s_t): in lerobot-train batches and in the fast buffer."""
    policy, pre, _, dataset = _dough_setup(dough_like_root, relative_rewards=True)
    raw = next(iter(torch.utils.data.DataLoader(dataset, batch_size=8, shuffle=False)))
    batch = pre(dict(raw))
    torch.testing.assert_close(batch[REWARD], raw[REWARD] - raw[OBS_IOU][:, 0])
    assert (batch[REWARD] < 0).any()  # IoU falls on some steps of the tiny dataset: not the absolute reward
    assert torch.isfinite(policy.forward(batch)[0])

    plain = LeRobotDataset(repo_id="test/dough_like", root=dough_like_root)
    keys = [OBS_IMAGE, OBS_STATE, OBS_GOAL]
    buffer = ReplayBuffer.from_dataset(plain, keys, pre, "cpu")
    stored = torch.stack(
        [plain[i][REWARD].reshape(()) - plain[i][OBS_IOU].reshape(()) for i in range(len(plain))]
    )
    torch.testing.assert_close(buffer.reward, stored)
    _, absolute_pre, _, _ = _dough_setup(dough_like_root)
    absolute = ReplayBuffer.from_dataset(plain, keys, absolute_pre, "cpu")
    torch.testing.assert_close(
        absolute.reward, torch.stack([plain[i][REWARD].reshape(()) for i in range(len(plain))])
    )


def test_relative_rewards_need_the_iou_column(point_mass_root):
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    with pytest.raises(ValueError, match=r"observation\.iou"):
        make_policy(IQLConfig(device="cpu", relative_rewards=True), ds_meta=meta)


class _RisingQ(torch.nn.Module):
    """A critic that prefers larger first action components: Q(s, a) = 10 * a_0."""

    def forward(self, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        return 10.0 * action[:, 0]


@pytest.mark.parametrize("alpha", [0.0, 2.5])
def test_ddpg_bc_follows_the_critic_off_the_data(point_mass_root, alpha):
    """The data's actions are all 0; the critic rises with a_0. Squared-error BC (alpha 0) stays at the data,
    the Q term moves a_0 up (AWR could not: every data action is the same)."""
    meta = LeRobotDataset(repo_id="test/point_mass", root=point_mass_root).meta
    cfg = IQLConfig(device="cpu", hidden_dims=(32, 32), policy_extraction="ddpg_bc", ddpg_bc_alpha=alpha)
    policy = make_policy(cfg, ds_meta=meta)
    policy.q1_target, policy.q2_target = _RisingQ(), _RisingQ()
    gen = torch.Generator().manual_seed(0)
    obs = {OBS_STATE: torch.rand(64, 2, generator=gen) * 2 - 1}
    action, reward, done = torch.zeros(64, 2), torch.zeros(64), torch.zeros(64)
    opt = torch.optim.Adam(policy.actor.parameters(), lr=1e-2)
    for _ in range(150):
        opt.zero_grad()
        policy.compute_loss(obs, obs, action, reward, done)[0].backward()
        opt.step()
    mean = policy.actor.act(obs)
    if alpha == 0.0:
        assert mean.abs().max() < 0.05
    else:
        assert mean[:, 0].mean() > 0.1 and mean[:, 1].abs().mean() < 0.05


def test_ddpg_bc_q_term_reaches_the_actor_only(dough_like_root):
    """The Q term is read on the target critics: its gradient moves the actor, never the online critics."""
    policy, pre, _, dataset = _dough_setup(
        dough_like_root, hidden_dims=(32, 32), encoder_channels=(8, 8, 8, 8), policy_extraction="ddpg_bc"
    )
    obs, _, action, _, _ = policy.split_batch(pre(next(iter(torch.utils.data.DataLoader(dataset, 4)))))
    _, q_action, _ = policy.actor.ddpg_bc_terms(obs, action)
    torch.minimum(policy.q1_target(obs, q_action), policy.q2_target(obs, q_action)).sum().backward()
    assert all(p.grad is None for net in (policy.q1, policy.q2, policy.value) for p in net.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.actor.parameters())
