"""Returns of a state-only IQL policy in a gymnasium environment (``lerobot-dough train --eval_env=<id>``).

The dough tasks have their own evaluation (``lerobot-dough evaluate``, ``lerobot-eval --env.type=dough``). For a
low-dimensional dataset a user brings (``lerobot-dough import-arrays``), this runs the policy's deterministic
action in any registered gymnasium env whose observation is the dataset's ``observation.state`` vector, with the
policy's own pre- and post-processors (through ``PolicyRunner``), as ``lerobot-eval`` would. The episodes run in
the one episode loop (``envs.episode.run_episode``): the env is a :class:`GymWorld`, whose observations carry
only the state (no image, goal or IoU) and whose steps hand on the env's reward.
"""

from __future__ import annotations

import difflib
import sys
from typing import Any

import numpy as np

from lerobot_dough.constants import OBS_STATE
from lerobot_dough.envs.episode import Observation, Transition, WorldStep, run_episode
from lerobot_dough.policies.runner import PolicyRunner
from lerobot_dough.utils.errors import DoughUserError

#: A gymnasium env's observation has no policy image and no goal.
_NO_IMAGE = np.zeros((0, 0, 3), dtype=np.uint8)
_NO_GOAL = np.zeros(0, dtype=np.float32)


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


def _observation(state: Any) -> Observation:
    return Observation(image=_NO_IMAGE, state=np.asarray(state, dtype=np.float32), goal=_NO_GOAL)


class GymWorld:
    """A gymnasium env with a state-vector observation, as a world of the episode loop: actions are clipped to
    its action space; each step's ``info["reward"]`` is the env's reward."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, seed: int) -> Observation:
        obs, _ = self.env.reset(seed=seed)
        return _observation(obs)

    def step(self, action: np.ndarray) -> WorldStep:
        space = self.env.action_space
        executed = np.clip(action, space.low, space.high).astype(space.dtype)
        obs, reward, terminated, truncated, _ = self.env.step(executed)
        return WorldStep(
            _observation(obs), executed, done=bool(terminated or truncated), info={"reward": reward}
        )


class StatePolicy:
    """A loaded state-only policy as an action source (its post-processed action, unchecked: not a dough one)."""

    def __init__(self, runner: PolicyRunner) -> None:
        self.runner = runner
        self.name = runner.name

    def reset(self) -> None:
        self.runner.reset()

    def act(self, observation: Observation) -> np.ndarray:
        return self.runner.act_vector({OBS_STATE: observation.state})

    def close(self) -> None:
        pass


def env_returns(
    policy: Any, preprocessor: Any, postprocessor: Any, env: Any, episodes: int, seed: int
) -> list[float]:
    """Undiscounted return of each of ``episodes`` episodes (reset seeds ``seed``, ``seed + 1``, ...)."""
    source = StatePolicy(PolicyRunner(policy, preprocessor, postprocessor, name="the trained policy"))
    world = GymWorld(env)
    was_training = policy.training
    policy.eval()
    returns = []
    for episode in range(episodes):
        total = [0.0]

        def add(t: Transition, total: list[float] = total) -> None:
            total[0] += float(t.after.info["reward"])

        # The env's own end (termination or its time limit) ends the episode, as in a plain gymnasium loop.
        run_episode(world, source, world.reset(seed + episode), max_steps=sys.maxsize, on_step=add)
        returns.append(total[0])
    policy.train(was_training)
    return returns
