"""Returns of a state-only IQL policy in a gymnasium environment (``lerobot-dough train --eval_env=<id>``).

The dough tasks have their own evaluation (``lerobot-dough evaluate``, ``lerobot-eval --env.type=dough``). For a
low-dimensional dataset a user brings (``lerobot-dough import-arrays``), this runs the policy's deterministic
action in any registered gymnasium env whose observation is the dataset's ``observation.state`` vector, with the
policy's own pre- and post-processors, as ``lerobot-eval`` would.
"""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from lerobot_dough.constants import OBS_STATE
from lerobot_dough.policies.runner import PolicyRunner
from lerobot_dough.utils.errors import DoughUserError


def make_eval_env(env_id: str) -> Any:
    """``gymnasium.make(env_id)``, with a clear error for an id that is not registered (and the nearest ones)."""
    import gymnasium as gym

    if env_id not in gym.registry:
        near = difflib.get_close_matches(env_id, list(gym.registry), n=3)
        hint = f" Did you mean {', '.join(near)}?" if near else ""
        raise DoughUserError(f"--eval_env: {env_id!r} is not a registered gymnasium environment id.{hint}")
    try:
        return gym.make(env_id)
    except (ImportError, gym.error.DependencyNotInstalled) as exc:
        raise DoughUserError(f"--eval_env: {env_id!r} needs a package that is not installed: {exc}") from exc


def check_env_matches(policy: Any, env: Any, env_id: str) -> None:
    """The env must give the policy's one input (``observation.state``) and take its action's shape."""
    keys = policy._input_keys()
    if keys != [OBS_STATE]:
        raise DoughUserError(
            f"--eval_env runs policies whose only input is {OBS_STATE}; this one reads {keys} "
            "(dough policies: lerobot-dough evaluate or lerobot-eval --env.type=dough)."
        )
    want = tuple(policy.config.input_features[OBS_STATE].shape)
    got = tuple(env.observation_space.shape or ())
    if got != want:
        raise DoughUserError(f"--eval_env {env_id}: its observations have shape {got}, the dataset's {want}.")
    action = tuple(policy.config.action_feature.shape)
    if tuple(env.action_space.shape or ()) != action:
        raise DoughUserError(
            f"--eval_env {env_id}: its actions have shape {env.action_space.shape}, the dataset's {action}."
        )


def env_returns(
    policy: Any, preprocessor: Any, postprocessor: Any, env: Any, episodes: int, seed: int
) -> list[float]:
    """Undiscounted return of each of ``episodes`` episodes (reset seeds ``seed``, ``seed + 1``, ...); the policy
    acts through ``PolicyRunner``, as every other consumer of a policy does."""
    runner = PolicyRunner(policy, preprocessor, postprocessor, name="the trained policy")
    was_training = policy.training
    policy.eval()
    low, high = env.action_space.low, env.action_space.high
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        runner.reset()
        total, done = 0.0, False
        while not done:
            action = runner.act_vector({OBS_STATE: np.asarray(obs, dtype=np.float32)})
            obs, reward, terminated, truncated, _ = env.step(
                np.clip(action, low, high).astype(env.action_space.dtype)
            )
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    policy.train(was_training)
    return returns
