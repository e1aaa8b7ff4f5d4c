"""IQL on cached frozen-encoder features: the same loss as image training, a checkpoint that acts from images,
a cache that is reused only when its settings match, and a policy that learns a simulated task."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from iql_data import SMALL, encoder_file
from lerobot.datasets import LeRobotDataset
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_dough.policies.iql import IQLConfig
from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder, random_shift
from lerobot_dough.policies.iql.modeling_iql import IMAGE_FEATURES
from lerobot_dough.training.data import FastDatasetConfig
from lerobot_dough.training.fast_train import FastTrainConfig, build_buffer, train
from lerobot_dough.training.features import FeatureEncoder, FeatureViewConfig
from lerobot_dough.training.replay_buffer import ReplayBuffer

REPO = "test/dough_like"


def _policy(root: Path, encoder: Path, **kwargs):
    meta = LeRobotDataset(REPO, root=root).meta
    cfg = IQLConfig(
        device="cpu", pretrained_encoder_path=str(encoder), freeze_encoder=True, **{**SMALL, **kwargs}
    )
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats)
    return policy, pre


def _train_cfg(root: Path, encoder: Path, out: Path, **kwargs) -> FastTrainConfig:
    policy_kwargs = kwargs.pop("policy", {})
    return FastTrainConfig(
        dataset=FastDatasetConfig(repo_id=REPO, root=str(root)),
        policy=IQLConfig(
            device="cpu",
            pretrained_encoder_path=str(encoder),
            freeze_encoder=True,
            **{**SMALL, **policy_kwargs},
        ),
        output_dir=str(out),
        **{"steps": 20, "batch_size": 8, "log_freq": 10, "eval_freq": 0, **kwargs},
    )


def test_cached_features_give_the_image_training_loss(dough_like_root: Path, tmp_path: Path) -> None:
    enc = encoder_file(tmp_path / "enc.safetensors")
    policy, pre = _policy(dough_like_root, enc, random_shift_pad=0)
    ds = LeRobotDataset(REPO, root=dough_like_root)
    images = ReplayBuffer.from_dataset(ds, policy._input_keys(), pre, "cpu")
    cfg = _train_cfg(dough_like_root, enc, tmp_path / "x", feature_views=1, policy={"random_shift_pad": 0})
    cached = build_buffer(cfg, ds, policy, pre, torch.device("cpu"))
    assert cached.features is not None and cached.features.shape[:2] == (1, len(images))
    assert set(cached.obs) == {"observation.state"}  # no image or goal kept: the features replace them

    idx = torch.tensor([0, 3, 5, 6, 9, 13, 20, 2])
    losses = []
    for buffer in (images, cached):
        torch.manual_seed(0)
        loss, metrics = policy.compute_loss(*buffer.batch(idx), update_reward_bound=False)
        losses.append((loss, torch.stack(list(metrics.values()))))
    # Same maths, different convolution batching: agreement to float32 rounding of the encoder's output.
    torch.testing.assert_close(losses[0][0], losses[1][0], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(losses[0][1], losses[1][1], rtol=1e-4, atol=1e-5)

    # The gradients of the trainable heads agree too.
    grads = []
    for buffer in (images, cached):
        policy.zero_grad(set_to_none=True)
        policy.compute_loss(*buffer.batch(idx), update_reward_bound=False)[0].backward()
        grads.append(torch.cat([p.grad.flatten() for p in policy.get_optim_params()]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-3, atol=1e-5)


def test_shifted_views_are_the_encoder_on_shifted_images() -> None:
    torch.manual_seed(1)
    enc = GoalConditionedEncoder((3, 32, 32), goal_dim=4, channels=(4, 4), goal_hidden_dim=8).requires_grad_(
        False
    )
    images, goals = torch.rand(5, 3, 32, 32), torch.rand(5, 4)
    views = FeatureEncoder(enc, FeatureViewConfig(n_views=3, shift_pad=2, seed=7))(images, goals)
    assert views.shape == (3, 5, enc.feature_dim)
    gen = torch.Generator().manual_seed(7)
    expected = [enc(images, goals)] + [enc(random_shift(images, 2, generator=gen), goals) for _ in range(2)]
    torch.testing.assert_close(views, torch.stack(expected), rtol=1e-4, atol=1e-5)
    assert not torch.allclose(views[1], views[0])  # the shifts are real


def test_feature_cache_is_reused_and_refused_when_settings_differ(
    dough_like_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    enc = encoder_file(tmp_path / "enc.safetensors")
    cache = tmp_path / "features"
    train(_train_cfg(dough_like_root, enc, tmp_path / "a", cache_dir=str(cache), feature_views=2))
    files = list(cache.glob("*.safetensors"))
    assert len(files) == 1

    def no_encoding(*args, **kwargs):
        raise AssertionError("the cached features should have been reused")

    monkeypatch.setattr(FeatureEncoder, "__call__", no_encoding)
    ckpt = train(
        _train_cfg(dough_like_root, enc, tmp_path / "b", cache_dir=str(cache), feature_views=2, seed=5)
    )
    assert (ckpt / "pretrained_model" / "model.safetensors").is_file()
    with pytest.raises(ValueError, match="views: cached 2, now 3"):
        train(_train_cfg(dough_like_root, enc, tmp_path / "c", cache_dir=str(cache), feature_views=3))
    # Another encoder's features are other features: they get their own file instead of the cached ones.
    monkeypatch.undo()
    other = encoder_file(tmp_path / "other.safetensors", seed=1)
    train(_train_cfg(dough_like_root, other, tmp_path / "d", cache_dir=str(cache), feature_views=2))
    assert len(list(cache.glob("*.safetensors"))) == 2


def test_a_cache_of_a_dataset_changed_since_is_refused(dough_like_root: Path, tmp_path: Path) -> None:
    import shutil

    root = tmp_path / "dataset"
    shutil.copytree(dough_like_root, root)
    enc = encoder_file(tmp_path / "enc.safetensors")
    cache = tmp_path / "features"
    train(_train_cfg(root, enc, tmp_path / "a", cache_dir=str(cache), feature_views=2))
    info = root / "meta" / "info.json"
    info.write_text(info.read_text().replace('"fps": ', '"fps":  '))  # re-written: other bytes, same frames
    with pytest.raises(ValueError, match="files: cached"):
        train(_train_cfg(root, enc, tmp_path / "b", cache_dir=str(cache), feature_views=2))


def test_features_need_a_frozen_encoder(dough_like_root: Path, tmp_path: Path) -> None:
    enc = encoder_file(tmp_path / "enc.safetensors")
    cfg = _train_cfg(dough_like_root, enc, tmp_path / "a", cache_features=True)
    cfg.policy.freeze_encoder = False
    with pytest.raises(ValueError, match="frozen encoder"):
        train(cfg)


def test_episode_selection_and_several_datasets(dough_like_root: Path, tmp_path: Path) -> None:
    enc = encoder_file(tmp_path / "enc.safetensors")
    policy, pre = _policy(dough_like_root, enc)
    ds = LeRobotDataset(REPO, root=dough_like_root)
    cfg = _train_cfg(dough_like_root, enc, tmp_path / "x", feature_views=2)
    full = build_buffer(cfg, ds, policy, pre, torch.device("cpu"))
    cfg.dataset.episodes = [2]
    cfg.extra_datasets = [FastDatasetConfig(repo_id=REPO, root=str(dough_like_root), episodes=[0, 1])]
    both = build_buffer(cfg, ds, policy, pre, torch.device("cpu"))
    assert len(both) == len(full)
    ep2 = full.episode_frames([2])
    n2 = ep2.numel()
    torch.testing.assert_close(both.features[:, :n2], full.features[:, ep2])
    torch.testing.assert_close(both.action[n2:], full.action[full.episode_frames([0, 1])])
    # Every frame links to the next frame of its own episode, the last to itself (and is done).
    assert torch.equal(both.episode_index[both.next_index], both.episode_index)
    assert both.episode_index.unique().numel() == 3
    last = both.next_index == torch.arange(len(both))
    assert torch.all(both.done[last] == 1.0) and int(last.sum()) == 3
    obs, *_ = both.batch(torch.arange(len(both)))
    assert obs[IMAGE_FEATURES].shape == (len(both), policy.config.encoder_feature_dim)


def test_feature_trained_checkpoint_acts_from_images_in_lerobot_eval(
    dough_like_root: Path, tmp_path: Path
) -> None:
    enc = encoder_file(tmp_path / "enc.safetensors", downsample=2)
    ckpt = train(
        _train_cfg(
            dough_like_root,
            enc,
            tmp_path / "run",
            steps=10,
            policy={"encoder_downsample": 2, "relief_input": True},
        )
    )
    model = ckpt / "pretrained_model"
    eval_dir = tmp_path / "eval"
    proc = subprocess.run(
        [
            str(Path(sys.executable).parent / "lerobot-eval"),
            f"--policy.path={model}",
            "--policy.device=cpu",
            "--env.type=dough",
            "--env.task=dent",
            "--env.fidelity=fast",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            f"--output_dir={eval_dir}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = next(eval_dir.rglob("eval_info.json"))
    assert info.stat().st_size > 0
    # The evaluated policy took images: its config keeps the image input and the encoder weights are inside.
    cfg = IQLConfig.from_pretrained(model)
    assert cfg.image_key == "observation.image" and cfg.encoder_downsample == 2
    # ... and read the relief around the gripper through the saved pre-processor's own step.
    assert cfg.relief_input and "observation.relief" in cfg.input_features
    steps = json.loads((model / "policy_preprocessor.json").read_text())["steps"]
    assert any(st.get("registry_name") == "dough_relief" and st["config"]["enabled"] for st in steps)


def test_policy_on_cached_features_beats_random_on_a_sim_task(dent_data: Path, tmp_path: Path) -> None:
    from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate
    from lerobot_dough.training.pretrain import PretrainConfig, pretrain

    enc = pretrain(
        PretrainConfig(
            dataset=FastDatasetConfig(repo_id="test/dent", root=str(dent_data)),
            output_dir=str(tmp_path / "pre"),
            epochs=2,
            batch_size=16,
            channels=SMALL["encoder_channels"],
            goal_hidden_dim=16,
            downsample=2,
            device="cpu",
        )
    )
    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id="test/dent", root=str(dent_data)),
            policy=IQLConfig(
                device="cpu",
                pretrained_encoder_path=str(enc),
                freeze_encoder=True,
                encoder_downsample=2,
                # The CPU presets' IQL settings: IoU changes as rewards, scaled so that AWR weighs them.
                relative_rewards=True,
                reward_scale=30.0,
                discount=0.9,
                **SMALL,
            ),
            output_dir=str(tmp_path / "iql"),
            steps=3000,
            batch_size=32,
            log_freq=500,
            eval_freq=0,
            feature_views=2,
        )
    )
    results = evaluate(
        EvaluateConfig(
            policies=[f"iql={ckpt / 'pretrained_model'}", "random=random"],
            tasks=["dent"],
            n_attempts=3,
            random_repo_id="test/dent",
            random_root=str(dent_data),
            output_dir=tmp_path / "eval",
            save_gifs=False,
            workers=1,
            fidelity="fast",
            seed=10_000,  # start-state seeds the data did not use
        )
    )
    best = {
        name: np.mean([max(r.ious) - r.ious[0] for r in results if r.policy == name])
        for name in ("iql", "random")
    }
    # Table 6.4's metric: the trained policy makes the dent (about +0.1 IoU) that random moves do not.
    assert best["iql"] > 0.03, best
    assert best["iql"] > best["random"] + 0.03, best


@pytest.mark.parametrize(
    ("kwargs", "flag"),
    [
        ({"test_fraction": -0.5}, "--test_fraction"),
        ({"feature_views": 0}, "--feature_views"),
        ({"steps": 0}, "--steps"),
    ],
)
def test_bad_trainer_settings_name_the_flag(kwargs: dict, flag: str) -> None:
    with pytest.raises(ValueError, match=flag):
        FastTrainConfig(**kwargs)
