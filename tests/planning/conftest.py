"""Shared pieces of the planner tests: pi_random's action pool and a runner for short sim attempts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_dough.actions import to_relative_action
from lerobot_dough.augment.checkpoints import WORLD_MODEL_FILE, save_model
from lerobot_dough.augment.world_model import WorldModel
from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.episode import EnvWorld, run_episode
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.sources.random import DatasetRandom

#: Evaluation fidelity of the experiment presets (and of these tests).
FIDELITY = "fast"
#: A 32 px U_theta of a few thousand parameters, as tests/augment makes them.
TINY = {"image_size": 32, "base_channels": 8, "channel_mults": (1, 2)}


def save_world_model(world: WorldModel, folder: Path) -> Path:
    """``folder/world_model.safetensors`` + ``.json`` as ``lerobot-dough train-world-model`` writes them; returns
    the folder."""
    save_model(world, folder / WORLD_MODEL_FILE)
    return folder


def random_policy(seed: int = 0) -> DatasetRandom:
    """pi_random over the relative actions of the eight reference scripts (scripted demonstrations, as D_src).

    A fresh one per call, so that its draws do not depend on which tests ran before in the same process.
    """
    relative = []
    for task in EVAL_TASKS.values():
        actions = np.asarray(task.script, dtype=np.float32)
        states = np.vstack([np.asarray(task.gripper, dtype=np.float32)[None], actions[:-1]])
        relative.append(to_relative_action(actions, states))
    return DatasetRandom(np.concatenate(relative), seed=seed)


def random_mean(task: str, seeds: tuple[int, ...], steps: int, draws: int = 3) -> float:
    """pi_random's mean last-state improvement over ``draws`` independent streams of its actions."""
    return float(np.mean([run_attempts(random_policy(d), task, seeds, steps) for d in range(draws)]))


def run_attempts(policy, task: str, seeds: tuple[int, ...], steps: int) -> list[float]:
    """Last-state IoU improvement of ``policy`` on ``task`` episodes of ``steps`` actions, one per seed."""
    out = []
    for seed in seeds:
        env = DoughEnv(
            task=task, action_mode="absolute", render_mode=None, fidelity=FIDELITY, episode_length=steps
        )
        world = EnvWorld(env)
        start = world.reset(seed=seed)
        episode = run_episode(world, policy, start, max_steps=steps)
        out.append(episode.ious[-1] - episode.ious[0])
    return out
