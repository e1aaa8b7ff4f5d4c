"""DoughEnv: gymnasium contract, action modes, clamping, seeding, info; LeRobot EnvConfig and processors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lerobot_dough.envs  # noqa: F401  (registers the gym ids)
from lerobot_dough.actions import to_relative_action
from lerobot_dough.constants import (
    DISPLAY_IMAGE_HW,
    FREE_MODE_TASK,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    TABLE_ROW_FRACTION,
)
from lerobot_dough.envs.configuration_dough import DoughEnvConfig, gym_id_for_task
from lerobot_dough.envs.dough_env import DoughEnv, known_tasks, task_horizon
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward.goals import offset_bounds


def _env(**kwargs) -> DoughEnv:
    kwargs.setdefault("fidelity", "fast")
    return DoughEnv(**kwargs)


@pytest.mark.parametrize("action_mode", ["relative", "absolute"])
def test_check_env_passes(action_mode: str) -> None:
    env = gym.make("gym_dough/Dent-v0", action_mode=action_mode, fidelity="fast")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_spaces() -> None:
    rel, ab = _env(action_mode="relative"), _env(action_mode="absolute")
    np.testing.assert_array_equal(rel.action_space.low, [-1, -1, -1, -1])
    np.testing.assert_array_equal(ab.action_space.low, [0, 0, -1, 0])
    np.testing.assert_array_equal(ab.action_space.high, [1, 1, 1, 1])
    obs, _info = rel.reset(seed=0)
    assert (
        obs["pixels"].shape == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3) and obs["pixels"].dtype == np.uint8
    )
    assert obs["agent_pos"].dtype == np.float32 and obs["agent_pos"].shape == (4,)
    assert obs["environment_state"].shape == (GOAL_WIDTH,)
    np.testing.assert_array_equal(obs["environment_state"], EVAL_TASKS["place_r"].goal())
    np.testing.assert_allclose(obs["agent_pos"], EVAL_TASKS["place_r"].gripper, atol=1e-6)
    assert rel.observation_space.contains(obs)


def test_relative_actions_map_to_absolute_ones() -> None:
    env = _env(task="dent", action_mode="relative")
    obs, _ = env.reset(seed=0)
    state = obs["agent_pos"].astype(np.float64)  # (0.5, 0.5, 0, 0)
    # translation / opening deltas add; dgamma steps cyclically: 0 -> 1 -> -1 -> 0
    np.testing.assert_allclose(
        env.to_absolute(np.array([0.1, -0.2, 0.4, 0.3])), [0.6, 0.3, 0.0, 0.3], atol=1e-6
    )
    expected_gammas = [1, -1, 0, -1]
    for dgamma, gamma in zip([1, 1, 1, -1], expected_gammas, strict=True):
        obs, _, _, _, info = env.step(np.array([0.02, -0.05, dgamma, 0.1], np.float32))
        state = state + np.array([0.02, -0.05, 0.0, 0.1])
        state[2] = gamma
        np.testing.assert_allclose(obs["agent_pos"], state, atol=1e-5)
        assert not info["clamped"]
    # The inverse (dataset side) recovers the relative action.
    absolute = env.to_absolute(np.array([-0.1, 0.05, -1.0, -0.2]))
    np.testing.assert_allclose(to_relative_action(absolute, state), [-0.1, 0.05, -1.0, -0.2], atol=1e-6)


def test_relative_and_absolute_modes_give_the_same_rollout() -> None:
    rel, ab = _env(task="cut", action_mode="relative"), _env(task="cut", action_mode="absolute")
    obs_r, _ = rel.reset(seed=3)
    obs_a, _ = ab.reset(seed=3)
    for target in [(0.5, 0.55, 0.0, 0.0), (0.5, 0.72, 1.0, 0.2), (0.45, 0.5, -1.0, 0.6)]:
        delta = to_relative_action(np.array(target), obs_r["agent_pos"].astype(np.float64))
        obs_r, *_ = rel.step(delta.astype(np.float32))
        obs_a, *_ = ab.step(np.array(target, np.float32))
        np.testing.assert_allclose(obs_r["agent_pos"], target, atol=1e-5)
        np.testing.assert_array_equal(obs_r["pixels"], obs_a["pixels"])


def test_same_seed_and_actions_give_the_same_images() -> None:
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, size=(3, 4)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = _env(task="goal_block", action_mode="relative")
        obs, info = env.reset(seed=11)
        frames, ious = [obs["pixels"]], [info["iou"]]
        for a in actions:
            obs, _, _, _, info = env.step(a)
            frames.append(obs["pixels"])
            ious.append(info["iou"])
        runs.append((np.stack(frames), ious, obs["environment_state"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    other, _ = _env(task="goal_block").reset(seed=12)
    assert not np.array_equal(other["pixels"], runs[0][0][0])


def test_goal_tasks_draw_random_offsets_within_bounds() -> None:
    env = _env(task="goal_snail")
    low, high = offset_bounds("snail")
    offsets = []
    for seed in range(5):
        env.reset(seed=seed)
        offsets.append(env.goal_offset)
        assert low <= env.goal_offset <= high
    assert len(set(offsets)) == 5


def test_out_of_workspace_commands_are_clamped_and_reported() -> None:
    env = _env(task="dent", action_mode="absolute")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5, 0.4, 0.0, 0.0], np.float32))
    assert not info["clamped"]
    # Fingertips below the table: the cell clamps y to the table row.
    obs, _, _, _, info = env.step(np.array([0.5, 0.95, 0.0, 0.0], np.float32))
    assert info["clamped"] and obs["agent_pos"][1] == pytest.approx(TABLE_ROW_FRACTION)
    np.testing.assert_allclose(info["executed_action"], [0.5, TABLE_ROW_FRACTION, 0, 0], atol=1e-6)
    # Outside the action Box: clipped to it.
    obs, _, _, _, info = env.step(np.array([1.7, 0.3, 0.0, -2.0], np.float32))
    assert info["clamped"] and obs["agent_pos"][0] == 1.0 and obs["agent_pos"][3] == 0.0
    rel = _env(task="dent", action_mode="relative")
    rel.reset(seed=0)
    obs, _, _, _, info = rel.step(np.array([0.9, 0.0, 0.0, 0.0], np.float32))  # 0.5 + 0.9 > 1
    assert info["clamped"] and obs["agent_pos"][0] == 1.0


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.array([np.nan, 0.0, 0.0, 0.0]), "NaN"),
        (np.array([0.0, np.inf, 0.0, 0.0]), "NaN or inf"),
        (np.zeros(3), r"expected 4 values .* shape \(3,\)"),
    ],
)
def test_bad_actions_raise(action: np.ndarray, match: str) -> None:
    env = _env(task="dent")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="unknown dough task"):
        _env(task="circle")
    with pytest.raises(ValueError, match="action_mode"):
        _env(action_mode="joint")
    with pytest.raises(ValueError, match="episode_length"):
        _env(episode_length=0)
    with pytest.raises(RuntimeError, match="reset"):
        _env().step(np.zeros(4, np.float32))


def test_info_reward_truncation_and_render() -> None:
    env = _env(task="dent", action_mode="relative", episode_length=3)
    _, info = env.reset(seed=0)
    assert 0.0 < info["iou"] < 1.0 and info["mask"].shape == (POLICY_IMAGE_SIZE,) * 2
    assert info["task"] == "dent" and isinstance(info["is_success"], bool)
    assert info["is_success"] == (info["iou"] >= env.success_threshold)
    hold = np.zeros(4, np.float32)
    for step in range(1, 4):
        _obs, reward, terminated, truncated, info = env.step(hold)
        assert reward == pytest.approx(info["iou"]) and not terminated
        assert truncated == (step == 3)
    assert env.render().shape == (*DISPLAY_IMAGE_HW, 3)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert _env(render_mode=None).render() is None
    relative = _env(task="dent", reward_mode="relative")
    _, info0 = relative.reset(seed=0)
    _, reward, *_, info1 = relative.step(np.array([0.0, 0.15, 0.0, 0.0], np.float32))
    assert reward == pytest.approx(info1["iou"] - info0["iou"])


def test_free_mode_has_no_goal_and_no_reward() -> None:
    env = _env(task=FREE_MODE_TASK)
    obs, info = env.reset(seed=0)
    assert not obs["environment_state"].any() and info["iou"] == 0.0
    _, reward, *_ = env.step(np.array([0.0, 0.2, 0.0, -1.0], np.float32))
    assert reward == 0.0


def test_every_task_has_a_registered_gym_id_with_its_horizon() -> None:
    for task in known_tasks():
        spec = gym.spec(gym_id_for_task(task))
        assert spec.max_episode_steps == task_horizon(task)
        assert spec.kwargs["task"] == task
    assert gym_id_for_task("place_r") == "gym_dough/PlaceR-v0"
    assert [task_horizon(t) for t in EVAL_TASKS] == [10, 10, 10, 10, 10, 10, 50, 50]
    env = gym.make("gym_dough/Merge-v0", fidelity="fast")
    assert env.unwrapped.task == "merge" and env.spec.max_episode_steps == 50
    env.close()


def test_env_config() -> None:
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env_config
    from lerobot.envs.utils import env_to_policy_features

    assert EnvConfig.get_choice_class("dough") is DoughEnvConfig
    cfg = make_env_config("dough", task="cut", action_mode="absolute")
    assert cfg.gym_id == "gym_dough/Cut-v0" and cfg.type == "dough"
    assert cfg.gym_kwargs["max_episode_steps"] == 10 and cfg.gym_kwargs["action_mode"] == "absolute"
    assert DoughEnvConfig(task="merge").gym_kwargs["episode_length"] == 50
    assert DoughEnvConfig().action_mode == "absolute"  # what every policy's post-processor hands out
    features = env_to_policy_features(cfg)
    assert features[OBS_IMAGE].shape == (3, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
    assert features[OBS_STATE].shape == (4,) and features[OBS_GOAL].shape == (GOAL_WIDTH,)
    with pytest.raises(ValueError, match="unknown dough task"):
        DoughEnvConfig(task="circle")
    with pytest.raises(ValueError, match="action_mode"):
        DoughEnvConfig(action_mode="joint")


def test_make_env_and_processors_yield_lerobot_keys() -> None:
    import torch
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    cfg = DoughEnvConfig(task="goal_split", fidelity="fast")
    envs = make_env(cfg, n_envs=2)
    vec = envs["dough"][0]
    try:
        assert isinstance(vec, gym.vector.SyncVectorEnv) and vec.num_envs == 2
        assert vec.call("_max_episode_steps") == (50, 50)
        obs, info = vec.reset(seed=[0, 1])
        assert info["iou"].shape == (2,)
        batch = preprocess_observation(obs)
        batch["task"] = list(vec.call("task_description"))
        pre, _post = cfg.get_env_processors()
        out = pre(batch)
        assert out[OBS_IMAGE].shape == (2, 3, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
        assert out[OBS_IMAGE].dtype == torch.float32 and float(out[OBS_IMAGE].max()) <= 1.0
        assert out[OBS_STATE].shape == (2, 4)
        assert out[OBS_GOAL].shape == (2, GOAL_WIDTH)
        assert "observation.environment_state" not in out
        torch.testing.assert_close(out[OBS_GOAL], torch.from_numpy(obs["environment_state"]))
        obs, reward, _terminated, _truncated, info = vec.step(vec.action_space.sample())
        assert reward.shape == (2,) and info["mask"].shape == (2, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
        assert "is_success" in info
    finally:
        vec.close()
