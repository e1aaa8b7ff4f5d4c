"""A real IQL checkpoint drives the game's correction mode and the 8-task evaluation's policy wrapper."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
)
from lerobot_dough.policies.iql.configuration_iql import IQLConfig
from lerobot_dough.policies.iql.fast_train import FastDatasetConfig, FastTrainConfig, train


@pytest.fixture(scope="module")
def checkpoint(dough_like_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("iql_ckpt") / "run"
    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id="test/dough_like", root=str(dough_like_root)),
            policy=IQLConfig(device="cpu", hidden_dims=(32, 32), encoder_channels=(8, 8, 16, 16)),
            output_dir=str(out),
            steps=5,
            batch_size=8,
            log_freq=5,
            eval_freq=0,
            seed=0,
        )
    )
    return Path(ckpt) / "pretrained_model"


def _check(action: np.ndarray) -> None:
    assert action.shape == (4,) and np.all(np.isfinite(action))
    assert np.all(action >= ABS_ACTION_LOW) and np.all(action <= ABS_ACTION_HIGH)
    assert action[2] in (-1.0, 0.0, 1.0)


def test_correction_mode_proposes_absolute_actions(checkpoint: Path) -> None:
    from lerobot_dough.teleoperators.dough_game.correction import PolicyProposer

    proposer = PolicyProposer(checkpoint)
    rng = np.random.default_rng(0)
    for gamma in (-1.0, 0.0, 1.0):  # states the tiny dataset never had must still give valid actions
        inputs = {
            OBS_IMAGE: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8),
            OBS_STATE: np.array([0.3, 0.4, gamma, 0.7], dtype=np.float32),
            OBS_GOAL: rng.uniform(0, 0.3, GOAL_WIDTH).astype(np.float32),
        }
        _check(proposer(inputs))


def test_evaluation_wrapper_runs_the_checkpoint_in_the_cell(checkpoint: Path) -> None:
    from lerobot_dough.envs.dough_env import DoughEnv
    from lerobot_dough.experiment.policies import PolicySpec, load_policy

    policy = load_policy(PolicySpec.parse(f"iql={checkpoint}"), None, seed=0)
    env = DoughEnv(task="dent", action_mode="absolute", fidelity="fast")
    obs, _ = env.reset(seed=0)
    policy.reset()
    action = policy.act(obs, "dent")
    _check(action)
    _, _, _, _, info = env.step(action)
    assert 0.0 <= info["iou"] <= 1.0
    env.close()
