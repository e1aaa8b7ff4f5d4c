"""Tiny LeRobot datasets for the IQL tests, written with LeRobot's real dataset API.

* `point_mass_dataset`: a low-dimensional 2-D reaching task (state only) with mixed-quality behaviour data.
* `dough_like_dataset`: frames with the dough schema keys (image, state, goal, absolute <x, y, gamma, d>
  actions, IoU-like reward, terminal frame with done) -- the shape of the real dough datasets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import (
    ACTION,
    ACTION_NAMES,
    DONE,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_IOU,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    REWARD,
    STATE_NAMES,
)

POINT_MASS_STEP = 0.2
POINT_MASS_HORIZON = 20


def point_mass_step(pos: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, float]:
    """Move by POINT_MASS_STEP * action (clipped to [-1, 1]); reward = 1 - distance to the origin."""
    new = np.clip(pos + POINT_MASS_STEP * np.clip(action, -1, 1), -1.0, 1.0)
    return new, float(1.0 - np.linalg.norm(new))


def point_mass_return(policy_fn, episodes: int = 8, seed: int = 0) -> float:
    """Average undiscounted return of ``policy_fn(pos) -> action`` over fixed start states."""
    rng = np.random.default_rng(seed)
    total = 0.0
    for _ in range(episodes):
        pos = rng.uniform(-1, 1, size=2).astype(np.float32)
        for _ in range(POINT_MASS_HORIZON):
            pos, r = point_mass_step(pos, policy_fn(pos))
            total += r
    return total / episodes


def point_mass_dataset(
    root: Path, episodes: int = 30, seed: int = 0, repo_id: str = "test/point_mass"
) -> LeRobotDataset:
    """Half random, half noisy-expert episodes of the point-mass task (a mixed-quality offline dataset)."""
    rng = np.random.default_rng(seed)
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (2,), "names": ["px", "py"]},
        ACTION: {"dtype": "float32", "shape": (2,), "names": ["vx", "vy"]},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id, fps=10, root=root, features=features, use_videos=False)
    for ep in range(episodes):
        pos = rng.uniform(-1, 1, size=2).astype(np.float32)
        for t in range(POINT_MASS_HORIZON):
            if ep % 2 == 0:
                action = rng.uniform(-1, 1, size=2)
            else:
                action = np.clip(-pos / POINT_MASS_STEP, -1, 1) + rng.normal(0, 0.3, size=2)
            action = np.clip(action, -1, 1).astype(np.float32)
            new, r = point_mass_step(pos, action)
            ds.add_frame(
                {
                    OBS_STATE: pos.astype(np.float32),
                    ACTION: action,
                    REWARD: np.array([r], dtype=np.float32),
                    DONE: np.array([t == POINT_MASS_HORIZON - 1]),
                    "task": "reach",
                }
            )
            pos = new
        ds.save_episode()
    ds.finalize()
    return ds


def dough_like_dataset(
    root: Path, episodes: int = 3, steps: int = 6, seed: int = 0, repo_id: str = "test/dough_like"
) -> LeRobotDataset:
    """Episodes in the dough schema: the image shows a blob at the state's (x, y); the goal is a fixed relief."""
    rng = np.random.default_rng(seed)
    size = POLICY_IMAGE_SIZE
    features = {
        OBS_IMAGE: {"dtype": "image", "shape": (size, size, 3), "names": ["height", "width", "channels"]},
        OBS_STATE: {"dtype": "float32", "shape": (4,), "names": list(STATE_NAMES)},
        OBS_GOAL: {"dtype": "float32", "shape": (GOAL_WIDTH,), "names": None},
        ACTION: {"dtype": "float32", "shape": (4,), "names": list(ACTION_NAMES)},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None},
        DONE: {"dtype": "bool", "shape": (1,), "names": None},
        OBS_IOU: {"dtype": "float32", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id, fps=5, root=root, features=features, use_videos=False)
    yy, xx = np.mgrid[0:size, 0:size] / size
    goal = np.zeros(GOAL_WIDTH, dtype=np.float32)
    goal[40:90] = 0.3
    for _ in range(episodes):
        iou = 0.1  # IoU(s_t): the previous step's reward IoU(s_{t+1}), as the dough schema defines it
        state = np.array(
            [rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), rng.integers(-1, 2), rng.uniform()], np.float32
        )
        for t in range(steps + 1):
            terminal = t == steps
            image = np.zeros((size, size, 3), dtype=np.uint8)
            blob = (xx - state[0]) ** 2 + (yy - state[1]) ** 2 < 0.01
            image[blob] = (40, 200, 60)
            image[..., 2] += 120  # blue curtain
            if terminal:
                action = state.copy()  # hold action
            else:
                action = np.array(
                    [
                        np.clip(state[0] + rng.normal(0, 0.1), 0, 1),
                        np.clip(state[1] + rng.normal(0, 0.1), 0, 1),
                        rng.integers(-1, 2),
                        rng.uniform(),
                    ],
                    dtype=np.float32,
                )
            reward = float(np.clip(1.0 - abs(action[0] - 0.5) - abs(action[1] - 0.5), 0, 1))
            ds.add_frame(
                {
                    OBS_IMAGE: image,
                    OBS_STATE: state.copy(),
                    OBS_GOAL: goal,
                    ACTION: action,
                    REWARD: np.array([reward], dtype=np.float32),
                    DONE: np.array([terminal]),
                    OBS_IOU: np.array([iou], dtype=np.float32),
                    "task": "block",
                }
            )
            state, iou = action.copy(), reward
        ds.save_episode()
    ds.finalize()
    return ds


#: Small IQL networks for tests.
SMALL = {"hidden_dims": (32, 32), "encoder_channels": (8, 8, 16, 16), "goal_hidden_dim": 16}


def encoder_file(path: Path, seed: int = 0, **kwargs) -> Path:
    """A 'pre-trained' encoder (random weights, non-zero FiLM so the goal matters) as pretrain writes it."""
    import torch
    from safetensors.torch import save_file

    from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder

    torch.manual_seed(seed)
    enc = GoalConditionedEncoder(
        (3, 128, 128), goal_dim=GOAL_WIDTH, channels=SMALL["encoder_channels"], goal_hidden_dim=16, **kwargs
    )
    torch.nn.init.normal_(enc.film[-1].weight, std=0.1)
    save_file({k: v.contiguous() for k, v in enc.state_dict().items()}, str(path))
    return path


def dent_dataset(root: Path, repo_id: str = "test/dent") -> Path:
    """Mixed-quality data on the simulated Dent task: noisy scripted dents and random moves."""
    from lerobot_dough.dataset.recorder import DoughRecorder
    from lerobot_dough.envs.dough_env import DoughEnv

    rng = np.random.default_rng(0)
    env = DoughEnv(task="dent", action_mode="absolute", render_mode=None, fidelity="fast")
    with DoughRecorder.create(repo_id, root, resume=False) as rec:
        for ep in range(16):
            obs, info = env.reset(seed=ep)
            rec.start_episode("dent", obs["environment_state"], "scripted", initial_iou=info["iou"])
            x = 0.5 + rng.normal(0, 0.02)
            if ep % 2 == 0:  # the reference dent at a random depth, a lift, then holding still
                up = rng.uniform(0.4, 0.5)
                actions = [(x, rng.uniform(0.6, 0.7), 0, 0), (x, up, 0, 0), (x, up, 0, 0), (x, up, 0, 0)]
            else:  # random moves of the closed gripper between lifts
                actions = [
                    (rng.uniform(0.2, 0.8), rng.uniform(0.45, 0.72), 0, 0),
                    (x, 0.4, 0, 0),
                    (rng.uniform(0.2, 0.8), rng.uniform(0.45, 0.72), 0, 0),
                    (x, 0.4, 0, 0),
                ]
            for a in actions:
                action = np.asarray(a, dtype=np.float32)
                image, state = obs["pixels"], obs["agent_pos"]
                obs, _, _, _, info = env.step(action)
                rec.add_transition(image, state, action, info["iou"])
            rec.end_episode(obs["pixels"], obs["agent_pos"], info["iou"])
    env.close()
    return root


def tiny_checkpoint(root: Path, out: Path, steps: int = 3, **policy: object) -> Path:
    """A few fast-trainer steps of a small image IQL on the dough-like dataset -> its ``pretrained_model``."""
    from lerobot_dough.policies.iql.configuration_iql import IQLConfig
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig, train

    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id="test/dough_like", root=str(root)),
            policy=IQLConfig(device="cpu", hidden_dims=(32, 32), encoder_channels=(8, 8, 16, 16), **policy),
            output_dir=str(out),
            steps=steps,
            batch_size=8,
            log_freq=steps,
            eval_freq=0,
            seed=0,
        )
    )
    return Path(ckpt) / "pretrained_model"
