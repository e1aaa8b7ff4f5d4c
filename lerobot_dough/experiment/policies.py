"""Policies the evaluation can run: any LeRobot checkpoint, pi_random (thesis 6.3), each task's reference
script (``scripted``, a ceiling for the tables) and the planners of ``lerobot_dough.planning`` (``oracle``, the
simulator oracle, another ceiling, and ``wm_mpc:MODELS_DIR``, the world-model planner).

Every policy here maps one raw env observation to one *absolute* action <x, y, gamma, d>, the interface the
simulated cell and the real robot both take.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from lerobot_dough.constants import ACTION, OBS_STATE


class EvalPolicy(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, observation: dict[str, np.ndarray], task: str) -> np.ndarray: ...


@dataclass
class PolicySpec:
    """``name=path`` on the command line; the path ``random`` selects pi_random, ``scripted`` the task's
    reference script, ``oracle[:OPTIONS]`` and ``wm_mpc:MODELS_DIR[:OPTIONS]`` the planners
    (``lerobot_dough.planning.spec``)."""

    name: str
    path: str

    @classmethod
    def parse(cls, text: str) -> PolicySpec:
        name, sep, path = text.partition("=")
        if not sep or not name or not path:
            raise ValueError(
                "a policy is given as NAME=PATH (PATH = checkpoint dir, 'random', 'scripted', 'oracle' or "
                "'wm_mpc:MODELS_DIR'), got "
                f"{text!r}"
            )
        return cls(name=name.strip(), path=path.strip())


class RandomDatasetPolicy:
    """pi_random: plays a relative action drawn uniformly from the source dataset's transitions.

    The relative action (see ``lerobot_dough.actions``) is re-applied to the current state, so the
    random policy moves like the demonstrations do, just without looking.
    """

    def __init__(self, relative_actions: np.ndarray, seed: int = 0, name: str = "random") -> None:
        if relative_actions.ndim != 2 or relative_actions.shape[1] != 4 or len(relative_actions) == 0:
            raise ValueError(
                f"need a non-empty (N, 4) array of relative actions, got {relative_actions.shape}"
            )
        self.name = name
        self._actions = relative_actions.astype(np.float32)
        self._rng = np.random.default_rng(seed)

    @classmethod
    def from_dataset(
        cls, repo_id: str, root: str | Path, seed: int = 0, name: str = "random"
    ) -> RandomDatasetPolicy:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        from lerobot_dough.actions import to_relative_action

        ds = LeRobotDataset(repo_id, root=root)
        table = ds.hf_dataset.with_format("numpy")
        actions = np.stack(table[ACTION]).astype(np.float32)
        states = np.stack(table[OBS_STATE]).astype(np.float32)
        return cls(to_relative_action(actions, states), seed=seed, name=name)

    def reset(self) -> None:  # stateless between attempts, apart from the rng stream
        return None

    def act(self, observation: dict[str, np.ndarray], task: str) -> np.ndarray:
        from lerobot_dough.actions import to_absolute_action

        rel = self._actions[self._rng.integers(len(self._actions))]
        return to_absolute_action(rel, np.asarray(observation["agent_pos"], dtype=np.float32))


class ScriptedTaskPolicy:
    """Plays the evaluation task's reference script (``EvalTask.script``), then holds the gripper still.

    Not a learned policy: it knows the task. Its row in the tables says how much of an improvement a known
    solution reaches within the horizon, the reference the learned policies are read against.
    """

    def __init__(self, name: str = "scripted") -> None:
        self.name = name
        self._step = 0

    def reset(self) -> None:
        self._step = 0

    def act(self, observation: dict[str, np.ndarray], task: str) -> np.ndarray:
        from lerobot_dough.envs.tasks import EVAL_TASKS

        if task not in EVAL_TASKS:
            raise ValueError(
                f"the scripted policy knows the evaluation tasks {sorted(EVAL_TASKS)}, not {task!r}"
            )
        script = EVAL_TASKS[task].script
        self._step += 1
        if self._step <= len(script):
            return np.asarray(script[self._step - 1], dtype=np.float32)
        return np.asarray(observation["agent_pos"], dtype=np.float32)  # hold


@dataclass
class LeRobotCheckpointPolicy:
    """A LeRobot ``pretrained_model`` folder, run through its saved pre/post-processors like lerobot-eval."""

    name: str
    path: Path
    task_env_processors: Any = None
    device: str = "cpu"
    _policy: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        if not (self.path / "config.json").is_file():
            raise FileNotFoundError(f"{self.path} is not a LeRobot checkpoint (no config.json)")
        cfg = PreTrainedConfig.from_pretrained(self.path)
        cfg.device = self.device
        cfg.pretrained_path = self.path
        self._policy = get_policy_class(cfg.type).from_pretrained(self.path, config=cfg)
        self._policy.eval()
        self._pre, self._post = make_pre_post_processors(
            policy_cfg=cfg,
            pretrained_path=str(self.path),
            preprocessor_overrides={"device_processor": {"device": self.device}},
        )
        # IQL checkpoints may hand on relative actions (their post-processor's `output_to`); the cell wants
        # absolute ones, so those are converted here with the current state.
        self.outputs_relative = bool(getattr(cfg, "uses_relative_actions", False)) and (
            getattr(cfg, "output_to", "absolute") == "relative"
        )

    def reset(self) -> None:
        self._policy.reset()

    def act(self, observation: dict[str, np.ndarray], task: str) -> np.ndarray:
        from lerobot.envs.utils import preprocess_observation

        from lerobot_dough.envs.configuration_dough import DoughEnvConfig

        batch = {k: v[None] for k, v in observation.items()}
        obs = preprocess_observation(batch)
        obs["task"] = [task]
        env_pre, _ = DoughEnvConfig(task=task).get_env_processors()
        obs = self._pre(env_pre(obs))
        with torch.inference_mode():
            action = self._policy.select_action(obs)
        action = self._post(action)
        action = np.asarray(action.detach().cpu().numpy()[0], dtype=np.float32)
        if self.outputs_relative:
            from lerobot_dough.actions import to_absolute_action

            action = to_absolute_action(action, np.asarray(observation["agent_pos"], dtype=np.float32))
        return action


def load_policy(spec: PolicySpec, random_source: tuple[str, str] | None, seed: int) -> EvalPolicy:
    from lerobot.utils.import_utils import register_third_party_plugins

    # As LeRobot's own scripts do: plug-in policy types (ours included) register on import.
    register_third_party_plugins()
    if spec.path == "random":
        if random_source is None:
            raise ValueError(
                "pi_random samples actions from a dataset: give --random_repo_id and --random_root"
            )
        # The name takes part in the seed: two pi_random entries (seeds of the baseline) draw different actions.
        salted = int(np.random.SeedSequence([seed, zlib.crc32(spec.name.encode())]).generate_state(1)[0])
        return RandomDatasetPolicy.from_dataset(*random_source, seed=salted, name=spec.name)
    if spec.path == "scripted":
        return ScriptedTaskPolicy(name=spec.name)
    from lerobot_dough.planning.spec import PlannerSpec, make_planner

    if PlannerSpec.is_planner(spec.path):
        return make_planner(spec.name, spec.path)  # type: ignore[return-value]
    return LeRobotCheckpointPolicy(name=spec.name, path=Path(spec.path))
