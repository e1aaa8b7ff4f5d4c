"""Sources that act without looking: uniform random actions and pi_random (thesis 6.3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_dough.actions import to_absolute_action
from lerobot_dough.constants import ACTION, OBS_STATE, TABLE_ROW_FRACTION
from lerobot_dough.envs.episode import Observation


class UniformRandom:
    """Uniform random absolute actions over the reachable image area (above the table line)."""

    def __init__(self, rng: np.random.Generator, name: str = "uniform") -> None:
        self.name = name
        self.rng = rng

    def reset(self) -> None:
        pass

    def act(self, observation: Observation) -> np.ndarray:
        r = self.rng
        return np.array(
            [r.uniform(0.1, 0.9), r.uniform(0.25, TABLE_ROW_FRACTION), r.choice([-1, 0, 1]), r.uniform(0, 1)]
        )

    def close(self) -> None:
        pass


class DatasetRandom:
    """pi_random: plays a relative action drawn uniformly from the source dataset's transitions.

    The relative action (see ``lerobot_dough.actions``) is re-applied to the current state, so the random
    policy moves like the demonstrations do, just without looking.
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
    ) -> DatasetRandom:
        return cls(dataset_relative_actions(repo_id, root), seed=seed, name=name)

    def reset(self) -> None:  # stateless between attempts, apart from the rng stream
        return None

    def act(self, observation: Observation) -> np.ndarray:
        rel = self._actions[self._rng.integers(len(self._actions))]
        return to_absolute_action(rel, np.asarray(observation.state, dtype=np.float32))

    def close(self) -> None:
        pass


def dataset_relative_actions(repo_id: str, root: str | Path) -> np.ndarray:
    """The relative actions (N, 4) float32 of every transition of a LeRobot dataset: pi_random's pool."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_dough.actions import to_relative_action

    ds = LeRobotDataset(repo_id, root=root)
    table = ds.hf_dataset.with_format("numpy")
    actions = np.stack(table[ACTION]).astype(np.float32)
    states = np.stack(table[OBS_STATE]).astype(np.float32)
    return to_relative_action(actions, states)
