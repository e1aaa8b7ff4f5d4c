"""LeRobot ``EnvConfig`` "dough": ``lerobot-eval --env.type=dough --env.task=<task>`` runs a policy in the cell.

``--env.task`` takes an evaluation task id (``place_r``, ``place_l``, ``dent``, ``cut``, ``smooth``, ``push``,
``merge``, ``snail``), a goal name (``block``, ..., random start and goal offset) or ``free``; the gym id is
``gym_dough/<CamelCase>-v0`` (e.g. ``gym_dough/PlaceR-v0``), registered by importing ``lerobot_dough.envs``.

Besides LeRobot's reward metrics, the envs it builds report the dough metrics (IoU of s_0, the last and the best
state, ``lerobot_dough.envs.eval_metrics``): logged when the evaluation ends and written to
``dough_metrics.json`` in ``--output_dir``; their videos show the goal line (``--env.goal_outline``).

The env's goal is its ``environment_state``: LeRobot's ``preprocess_observation`` makes it
``observation.environment_state``, and the env processors (``make_env_pre_post_processors``, i.e.
:meth:`DoughEnvConfig.get_env_processors`) rename it to the policies' ``observation.goal``; a gymnasium loop in
Python needs both (docs/tasks.md, "A policy in the gymnasium env from Python").
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.processor import PolicyProcessorPipeline, RenameObservationsProcessorStep
from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_dough.constants import (
    ACTION,
    ACTION_DIM,
    DATASET_FPS,
    ENV_GOAL,
    ENV_PIXELS,
    ENV_STATE,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
)

if TYPE_CHECKING:
    from lerobot_dough.envs.eval_metrics import MetricsOutput


def gym_name(task: str) -> str:
    """``place_r`` -> ``PlaceR``: the name part of the gym id of a dough task."""
    return "".join(part.capitalize() for part in task.split("_"))


def gym_id_for_task(task: str) -> str:
    """Registered gymnasium id of a dough task, e.g. ``gym_dough/PlaceR-v0``."""
    return f"gym_dough/{gym_name(task)}-v0"


@EnvConfig.register_subclass("dough")
@dataclass
class DoughEnvConfig(EnvConfig):
    """The simulated dough cell (``lerobot_dough.envs.dough_env.DoughEnv``) for LeRobot's scripts."""

    # Task: an evaluation task id (place_r | place_l | dent | cut | smooth | push | merge | snail), a goal
    # name (goal_<name>, or a goal name that is no task id) or free.
    task: str | None = "place_r"
    # Control rate reported to LeRobot (frames per second of recordings).
    fps: int = DATASET_FPS
    # Steps per episode; None = the task's horizon (10 or 50 for the evaluation tasks, 50 otherwise).
    episode_length: int | None = None
    # Action mode: absolute | relative (absolute: what every policy's post-processor hands out; relative: the
    # thesis's relative action space, 5.1.3, for other gymnasium agents).
    action_mode: str = "absolute"
    # Reward mode: absolute (reward IoU(s_{t+1})) | relative (the IoU change).
    reward_mode: str = "absolute"
    # Simulator fidelity preset: fast | default | high.
    fidelity: str = "default"
    # An episode counts as a success once the IoU reaches this.
    success_threshold: float = 0.8
    # Seeded appearance randomisation (lighting, colours) at every reset.
    randomize_appearance: bool = False
    # Gymnasium render mode: rgb_array (the only one).
    render_mode: str = "rgb_array"
    # Draw the goal line over rendered frames (lerobot-eval's videos), as the game shows it. The policy's
    # observation image never has it.
    goal_outline: bool = True
    # Where the dough metrics (IoU of s_0, last and best state per episode, and averages) go as JSON. None:
    # dough_metrics.json in the --output_dir of the lerobot-eval / lerobot-train command line that set
    # --env.type=dough (logged only when there is none).
    metrics_path: str | None = None
    # The env's observation / action features as LeRobot sees them. The goal travels as "environment_state"
    # (the only extra key preprocess_observation forwards).
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            ENV_PIXELS: PolicyFeature(
                type=FeatureType.VISUAL, shape=(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
            ),
            ENV_STATE: PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
            ENV_GOAL: PolicyFeature(type=FeatureType.ENV, shape=(GOAL_WIDTH,)),
        }
    )
    # Env observation key -> policy feature key (the goal becomes observation.goal, as in the datasets).
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            ENV_PIXELS: OBS_IMAGE,
            ENV_STATE: OBS_STATE,
            ENV_GOAL: OBS_GOAL,
        }
    )
    # lerobot-eval: environments of different tasks evaluated in parallel threads.
    max_parallel_tasks: int = 1
    # Skip gymnasium's env checker in gym.make.
    disable_env_checker: bool = True

    def __post_init__(self) -> None:
        from lerobot_dough.envs.dough_env import ACTION_MODES, REWARD_MODES, known_tasks
        from lerobot_dough.envs.task_variants import is_variant_id

        # A held-out variant has no gym id (lerobot-eval cannot make it) but its env processors are a task's.
        if self.task not in known_tasks() and not is_variant_id(str(self.task)):
            raise ValueError(f"unknown dough task {self.task!r}; choose one of {known_tasks()}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"env.action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"env.reward_mode must be one of {REWARD_MODES}, got {self.reward_mode!r}")

    @property
    def package_name(self) -> str:
        # Imported by EnvConfig.create_envs when the gym id is not registered yet.
        return "lerobot_dough.envs"

    @property
    def gym_id(self) -> str:
        from lerobot_dough.envs.task_variants import is_variant_id

        if is_variant_id(str(self.task)):
            raise ValueError(
                f"the held-out variant {self.task!r} is not a registered gym id; evaluate it with "
                "`lerobot-dough evaluate --task_set=heldout` (docs/tasks.md)"
            )
        return gym_id_for_task(str(self.task))

    @property
    def horizon(self) -> int:
        from lerobot_dough.envs.dough_env import task_horizon

        return self.episode_length if self.episode_length is not None else task_horizon(str(self.task))

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "action_mode": self.action_mode,
            "reward_mode": self.reward_mode,
            "episode_length": self.horizon,
            "render_mode": self.render_mode,
            "success_threshold": self.success_threshold,
            "fidelity": self.fidelity,
            "randomize_appearance": self.randomize_appearance,
            "goal_outline": self.goal_outline,
            # consumed by gym.make: the TimeLimit that lerobot-eval reads as `_max_episode_steps`
            "max_episode_steps": self.horizon,
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """The vector env ``EnvConfig.create_envs`` builds, recording the dough metrics (``eval_metrics``).

        LeRobot scores only rewards and successes and offers no hook for an env's own metrics; this override is
        the one place a LeRobot env type decides what its vector env is.
        """
        from lerobot_dough.envs.eval_metrics import DoughAsyncVectorEnv, DoughSyncVectorEnv

        gym_id, kwargs, disable_checker = self.gym_id, self.gym_kwargs, self.disable_env_checker

        def make_one() -> gym.Env:
            return gym.make(gym_id, disable_env_checker=disable_checker, **kwargs)

        fns = [make_one for _ in range(n_envs)]
        output = self.metrics_output()
        # As LeRobot: asynchronous only for several envs, autoreset in the same step (its rollout expects that).
        if use_async_envs and n_envs > 1:
            vec: gym.vector.VectorEnv = DoughAsyncVectorEnv(
                fns, output, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, context="forkserver"
            )
        else:
            vec = DoughSyncVectorEnv(fns, output, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        return {self.type: {0: vec}}

    def metrics_output(self, argv: Sequence[str] | None = None) -> MetricsOutput:
        """Where the dough metrics go and how many episodes count (see ``metrics_path``).

        The env never sees LeRobot's ``EvalPipelineConfig``; like LeRobot's own config (which re-reads
        ``--policy.path`` from the command line), the output folder and ``--eval.n_episodes`` are read from the
        command line or its ``--config_path`` file (e.g. configs/eval/dough.yaml), and only from one that chose
        this env type.
        """
        from lerobot.configs.default import EvalConfig

        from lerobot_dough.envs.eval_metrics import METRICS_FILE, MetricsOutput

        args = list(sys.argv[1:] if argv is None else argv)
        ours = _setting(args, "env.type") == self.type
        path = Path(self.metrics_path) if self.metrics_path else None
        if path is None and ours and (out := _setting(args, "output_dir")):
            path = Path(out) / METRICS_FILE
        n_episodes = None
        if ours:
            # LeRobot runs whole batches and keeps the first n_episodes; its default applies when none is given.
            value = _setting(args, "eval.n_episodes")
            n_episodes = int(value) if value else EvalConfig.n_episodes
        env = {
            "task": self.task,
            "episode_length": self.horizon,
            "action_mode": self.action_mode,
            "reward_mode": self.reward_mode,
            "fidelity": self.fidelity,
        }
        return MetricsOutput(path=path, max_episodes=n_episodes, env=env)

    def get_env_processors(self):
        """Rename ``observation.environment_state`` (the goal) to ``observation.goal``, as in the datasets."""
        rename = RenameObservationsProcessorStep(rename_map={OBS_ENV_STATE: OBS_GOAL})
        return PolicyProcessorPipeline(steps=[rename]), PolicyProcessorPipeline(steps=[])


#: The flags the env reads from its command line (see ``metrics_output``).
_FLAGS = ("env.type", "output_dir", "eval.n_episodes", "config_path")


def _cli_values(args: Sequence[str]) -> dict[str, str | None]:
    """``--name=value`` / ``--name value`` of :data:`_FLAGS` in ``args``, parsed as draccus's argparse parser
    parses them (the last of repeated flags wins); every other argument is left alone."""
    import argparse

    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    for name in _FLAGS:
        parser.add_argument(f"--{name}", dest=name)
    known, _ = parser.parse_known_args(list(args))
    return vars(known)


def _setting(args: Sequence[str], name: str) -> str | None:
    """``--name`` from ``args``, else from their ``--config_path`` file: the command line wins, as in the parser."""
    from lerobot_dough.utils.configs import read_config
    from lerobot_dough.utils.errors import DoughUserError

    values = _cli_values(args)
    value, config_path = values[name], values["config_path"]
    if value is not None or not config_path:
        return value
    try:
        data: object = read_config(Path(config_path))  # YAML or JSON, as the parser reads it
    except DoughUserError:
        return None  # the parser reports what is wrong with the file
    for key in name.split("."):
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    return None if data is None or isinstance(data, dict | list) else str(data)
