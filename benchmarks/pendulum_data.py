"""Mixed-quality offline Pendulum-v1 data for the IQL benchmarks, as a LeRobot dataset and a d3rlpy .npz.

Half of the episodes come from a noisy energy-pumping swing-up + PD balance controller, half from uniform
random torques. Episodes are 200 steps (Pendulum's time limit): truncated, never terminal.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from lerobot_dough.dataset.arrays import dataset_from_arrays

REPO_ID = "bench/pendulum_mixed"
ACTION_LOW, ACTION_HIGH = np.array([-2.0], np.float32), np.array([2.0], np.float32)


def heuristic_action(obs: np.ndarray, rng: np.random.Generator, noise: float = 0.5) -> np.ndarray:
    """Swing up by pumping energy, balance with PD near the top; Gaussian noise on the torque."""
    cos, sin, dtheta = obs
    theta = np.arctan2(sin, cos)
    if cos > 0.85:
        u = -(10.0 * theta + 2.0 * dtheta)
    else:
        energy = 0.5 * dtheta**2 + 15.0 * cos  # theta'' = 15 sin(theta) + 3 u
        u = 2.0 * np.sign(dtheta * (15.0 - energy) + 1e-6)
    return np.clip(np.array([u + rng.normal(0, noise)], np.float32), ACTION_LOW, ACTION_HIGH)


def collect(episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(seed)
    out = []
    for ep in tqdm(range(episodes), desc="pendulum episodes", leave=False):
        obs, _ = env.reset(seed=seed + ep)
        rows: dict[str, list] = {"obs": [], "action": [], "reward": []}
        done = False
        while not done:
            if ep % 2 == 0:
                action = heuristic_action(obs, rng)
            else:
                action = rng.uniform(ACTION_LOW, ACTION_HIGH).astype(np.float32)
            nxt, r, term, trunc, _ = env.step(action)
            rows["obs"].append(obs.astype(np.float32))
            rows["action"].append(action)
            rows["reward"].append(np.float32(r))
            obs, done = nxt, term or trunc
        out.append({k: np.asarray(v) for k, v in rows.items()})
    return out


def _timeouts(eps: list[dict[str, np.ndarray]]) -> np.ndarray:
    """True at each episode's last frame."""
    return np.concatenate([np.arange(len(e["reward"])) == len(e["reward"]) - 1 for e in eps])


def write_datasets(root: Path, episodes: int = 20, seed: int = 0) -> tuple[Path, Path]:
    """Write the LeRobot dataset (``root/lerobot``) and the d3rlpy arrays (``root/d3rlpy.npz``)."""
    eps = collect(episodes, seed)
    ds_root = root / "lerobot"
    if not ds_root.exists():
        # Truncated, not terminal: like d3rlpy's timeouts (the fast path never bootstraps past an episode's last
        # frame either way).
        dataset_from_arrays(
            REPO_ID,
            ds_root,
            observations=np.concatenate([e["obs"] for e in eps]),
            actions=np.concatenate([e["action"] for e in eps]),
            rewards=np.concatenate([e["reward"] for e in eps]),
            timeouts=_timeouts(eps),
            fps=20,
            task="pendulum",
            state_names=["cos", "sin", "dtheta"],
            action_names=["torque"],
        )
    npz = root / "d3rlpy.npz"
    timeouts = _timeouts(eps)
    np.savez(
        npz,
        observations=np.concatenate([e["obs"] for e in eps]),
        actions=np.concatenate([e["action"] for e in eps]),
        rewards=np.concatenate([e["reward"] for e in eps]),
        terminals=np.zeros(len(timeouts), dtype=bool),
        timeouts=timeouts,
        action_low=ACTION_LOW,
        action_high=ACTION_HIGH,
    )
    return ds_root, npz


def evaluate_checkpoint(pretrained_dir: Path, episodes: int = 5) -> float:
    """Average Pendulum-v1 return of a saved IQL checkpoint (deterministic actions), as ``train --eval_env``
    measures it."""
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
    from lerobot_dough.training.gym_eval import env_returns

    policy = IQLPolicy.from_pretrained(pretrained_dir)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(pretrained_dir))
    return float(np.mean(env_returns(policy, pre, post, gym.make("Pendulum-v1"), episodes, seed=10_000)))
