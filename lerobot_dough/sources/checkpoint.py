"""A LeRobot policy checkpoint as an action source, run through ``policies.PolicyRunner``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_dough.envs.episode import Observation
from lerobot_dough.policies.runner import PolicyRunner


class Checkpoint:
    """A LeRobot ``pretrained_model`` folder (config.json, weights, its saved processors).

    With an evaluation task the observation goes in as ``lerobot-eval`` feeds it (``PolicyRunner.act_env``: the
    env keys and the task's env processors), so the numbers match ``lerobot-eval``'s; without one (recording, the
    game) under the dataset keys (``PolicyRunner.act``).
    """

    def __init__(self, path: str | Path, name: str | None = None, device: str | None = "cpu") -> None:
        self.path = Path(path)
        self.name = name if name is not None else str(path)
        self.runner = PolicyRunner.from_checkpoint(self.path, device=device)

    def reset(self) -> None:
        self.runner.reset()

    def act(self, observation: Observation) -> np.ndarray:
        if observation.task:
            return self.runner.act_env(observation.env(), observation.task)
        return self.runner.act(observation.inputs())

    def close(self) -> None:
        pass
