"""The simulated dough cell as a gymnasium env and a LeRobot ``EnvConfig`` ("dough").

Importing this package registers ``--env.type=dough`` with LeRobot and one gymnasium id per task
(``gym_dough/<CamelCase task>-v0``, with the task's horizon as ``max_episode_steps``): the 8 evaluation tasks
(``PlaceR``, ``PlaceL``, ``Dent``, ``Cut``, ``Smooth``, ``Push``, ``Merge``, ``Snail``), the random-start goal
tasks ``GoalBlock`` ... ``GoalSnail`` (aliases ``Block``, ``Split``) and ``Free``.
"""

from __future__ import annotations

import gymnasium as gym

from lerobot_dough.constants import FREE_MODE_TASK, GOAL_NAMES
from lerobot_dough.envs.configuration_dough import DoughEnvConfig, gym_id_for_task
from lerobot_dough.envs.tasks import EVAL_TASKS, EvalTask

_ENTRY_POINT = "lerobot_dough.envs.dough_env:DoughEnv"


def register_gym_envs() -> None:
    """Register every dough task with gymnasium (idempotent)."""
    from lerobot_dough.envs.dough_env import known_tasks, task_horizon

    for task in known_tasks():
        gym_id = gym_id_for_task(task)
        if gym_id in gym.registry:
            continue
        gym.register(
            id=gym_id,
            entry_point=_ENTRY_POINT,
            max_episode_steps=task_horizon(task),
            kwargs={"task": task},
        )


register_gym_envs()

__all__ = [
    "EVAL_TASKS",
    "FREE_MODE_TASK",
    "GOAL_NAMES",
    "DoughEnvConfig",
    "EvalTask",
    "gym_id_for_task",
    "register_gym_envs",
]
