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
from typing import Protocol

import numpy as np

from lerobot_dough.constants import ACTION, OBS_STATE
from lerobot_dough.policies.runner import PolicyRunner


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
    """A LeRobot ``pretrained_model`` folder, run like lerobot-eval runs it (``PolicyRunner.act_env``)."""

    name: str
    path: Path
    device: str = "cpu"
    _runner: PolicyRunner = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._runner = PolicyRunner.from_checkpoint(self.path, device=self.device)

    def reset(self) -> None:
        self._runner.reset()

    def act(self, observation: dict[str, np.ndarray], task: str) -> np.ndarray:
        return self._runner.act_env(observation, task)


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
