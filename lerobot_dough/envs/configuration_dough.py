"""LeRobot ``EnvConfig`` "dough": ``lerobot-eval --env.type=dough --env.task=<task>`` runs a policy in the cell.

``--env.task`` takes an evaluation task id (``place_r``, ``place_l``, ``dent``, ``cut``, ``smooth``, ``push``,
``merge``, ``snail``), a goal name (``block``, ..., random start and goal offset) or ``free``; the gym id is
``gym_dough/<CamelCase>-v0`` (e.g. ``gym_dough/PlaceR-v0``), registered by importing ``lerobot_dough.envs``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.processor import PolicyProcessorPipeline, RenameObservationsProcessorStep
from lerobot.utils.constants import OBS_ENV_STATE

from lerobot_dough.constants import (
    ACTION,
    ACTION_DIM,
    DATASET_FPS,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
)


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
    # Action mode: relative | absolute (relative: thesis 5.1.3, what the IQL policies output).
    action_mode: str = "relative"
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
    # The env's observation / action features as LeRobot sees them. The goal travels as "environment_state"
    # (the only extra key preprocess_observation forwards).
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "pixels": PolicyFeature(type=FeatureType.VISUAL, shape=(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(ACTION_DIM,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(GOAL_WIDTH,)),
        }
    )
    # Env observation key -> policy feature key (the goal becomes observation.goal, as in the datasets).
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "pixels": OBS_IMAGE,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_GOAL,
        }
    )
    # lerobot-eval: environments of different tasks evaluated in parallel threads.
    max_parallel_tasks: int = 1
    # Skip gymnasium's env checker in gym.make.
    disable_env_checker: bool = True

    def __post_init__(self) -> None:
        from lerobot_dough.envs.dough_env import ACTION_MODES, REWARD_MODES, known_tasks

        if self.task not in known_tasks():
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
            # consumed by gym.make: the TimeLimit that lerobot-eval reads as `_max_episode_steps`
            "max_episode_steps": self.horizon,
        }

    def get_env_processors(self):
        """Rename ``observation.environment_state`` (the goal) to ``observation.goal``, as in the datasets."""
        rename = RenameObservationsProcessorStep(rename_map={OBS_ENV_STATE: OBS_GOAL})
        return PolicyProcessorPipeline(steps=[rename]), PolicyProcessorPipeline(steps=[])
