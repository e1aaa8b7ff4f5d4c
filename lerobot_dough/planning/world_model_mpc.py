"""The world-model planner: the oracle's search, scored on U_theta's predicted images instead of the simulator.

It sees what a learned policy sees: the camera image, the gripper's own state <x, y, gamma, d> (U_theta is
conditioned on it) and the goal. No simulator state, so it runs wherever the observations come from: the
simulated env, the ``dough_sim`` robot, the real cell.

Per decision the CEM's candidate sequences are rolled out together through U_theta as a batch (the
augmentation's ``ModelAugmenter.advance``: the image shrunk to the model's resolution, the predicted change
carried back at the camera's with its detail kept, optionally re-projected by U_psi), the gripper state after
each action being the action itself (the robot reaches its target; ``planning_bounds`` keeps targets above the
table). The predicted last image of each sequence goes through the reward pipeline against the goal
(``planning.objective``), and the first action of the best sequence is returned, with the receding horizon of
``planning.receding``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lerobot_dough.augment.checkpoints import load_diffusion, load_world_model
from lerobot_dough.augment.diffusion import ReprojectionModel
from lerobot_dough.augment.imaging import to_model, to_uint8
from lerobot_dough.augment.model_aug import REPROJECT_CODES, ModelAugConfig, ModelAugmenter
from lerobot_dough.augment.world_model import WorldModel
from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.envs.episode import Observation
from lerobot_dough.planning.cem import CEMConfig
from lerobot_dough.planning.receding import RecedingHorizon

#: Default search budget: 24 candidates x 2 steps x 2 iterations, elites a quarter of the candidates (sized for
#: 2 evaluation workers on 2 CPU cores; docs/planning.md has the time a decision takes).
WORLD_MODEL_BUDGET = CEMConfig(candidates=24, horizon=2, iterations=2, elites=6)
#: Predicted IoU gain over holding still below which the planner holds (``RecedingHorizon.min_gain``): it
#: stops a weak U_theta's small spurious gains; the study's U_theta predicts larger ones for contacts it gets
#: wrong (docs/planning.md, "Measured").
WORLD_MODEL_MIN_GAIN = 0.02


def load_models(
    models_dir: str | Path, reproject: str = "none"
) -> tuple[WorldModel, ReprojectionModel | None]:
    """U_theta (and U_psi when ``reproject`` is not "none") from a ``train-world-model`` output folder."""
    if reproject not in REPROJECT_CODES:
        raise ValueError(f"reproject must be one of {sorted(REPROJECT_CODES)}, got {reproject!r}")
    world = load_world_model(models_dir)
    if reproject == "none":
        return world, None
    return world, load_diffusion(models_dir, required_by=f"reproject={reproject}")


class WorldModelPlanner:
    """An action source (``envs.episode.ActionSource``) planning on U_theta's predictions (see the module docstring)."""

    def __init__(
        self,
        world: WorldModel,
        diffusion: ReprojectionModel | None = None,
        name: str = "wm_mpc",
        config: CEMConfig | None = None,
        reproject: str = "none",
        k: int = 10,
        min_gain: float = WORLD_MODEL_MIN_GAIN,
        device: str = "cpu",
        seed: int = 0,
    ) -> None:
        self.name = name
        self.config = (config or WORLD_MODEL_BUDGET).validate()
        aug = ModelAugConfig(reproject=reproject, k=k, batch_size=self.config.candidates)  # type: ignore[arg-type]
        self.augmenter = ModelAugmenter(world, diffusion, aug, device=device)
        self._seed = seed
        self._receding = RecedingHorizon(self.config, min_gain)
        self.reset()

    @classmethod
    def from_models_dir(
        cls, models_dir: str | Path, reproject: str = "none", **kwargs: object
    ) -> WorldModelPlanner:
        world, diffusion = load_models(models_dir, reproject)
        return cls(world, diffusion, reproject=reproject, **kwargs)  # type: ignore[arg-type]

    def reset(self) -> None:
        self._receding.reset()
        self._rng = np.random.default_rng(self._seed)
        self._generator = torch.Generator().manual_seed(self._seed)

    def act(self, observation: Observation) -> np.ndarray:
        image = np.asarray(observation.image, dtype=np.uint8)
        state = np.asarray(observation.state, dtype=np.float32)
        goal = np.asarray(observation.goal, dtype=np.float32)
        # Outside an evaluation task (the game) the search uses its full horizon.
        return self._receding.decide(
            observation.task,
            state.astype(np.float64),
            goal,
            lambda seqs: self.predict(image, state, seqs),
            self._rng,
        )

    def close(self) -> None:
        pass

    @property
    def last_outcome(self) -> np.ndarray | None:
        """U_theta's predicted camera image at the end of the last decision's chosen sequence."""
        return self._receding.last_outcome

    @property
    def last_score(self) -> float | None:
        """The score of that prediction (``planning.objective``)."""
        return self._receding.last_score

    def predict(self, image: np.ndarray, state: np.ndarray, sequences: np.ndarray) -> np.ndarray:
        """The predicted last image (n, H, W, 3) uint8 of each (horizon, 4) sequence played from ``image``."""
        aug = self.augmenter
        n = len(sequences)
        size = image.shape[0]
        # Kept at the camera's resolution between steps when the model runs smaller (ModelAugConfig.keep_detail).
        x = to_model(image[None], max(size, aug.size), aug.device).expand(n, -1, -1, -1)
        s = torch.as_tensor(np.tile(state, (n, 1)), dtype=torch.float32, device=aug.device)
        for t in range(sequences.shape[1]):
            a = torch.as_tensor(sequences[:, t], dtype=torch.float32, device=aug.device)
            x = aug.advance(x, a, s, self._generator)
            s = a
        return to_uint8(x, POLICY_IMAGE_SIZE)
