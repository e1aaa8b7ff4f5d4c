"""Receding-horizon control shared by the planners: one CEM search per decision, its first action executed.

The search never plans past the episode's end: with ``r`` steps left it optimises ``min(horizon, r)`` actions,
so the last decision picks the best single action for the last state, the one Table 6.3 scores. The previous
plan, shifted by one step (its last action repeated), is the next search's mean and one of its candidates, and
"hold still" (every action = the current state) is always another: a search that finds nothing better keeps
the dough as it is. With ``min_gain`` > 0 the plan must beat holding still by that much, else the planner
holds: a learned model's errors are gains too (a cut it does not predict looks like a small improvement), and
this keeps the planner from acting on gains within its error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from lerobot_dough.planning.cem import CEM, CEMConfig, planning_bounds
from lerobot_dough.planning.objective import outcome_scores

#: Outcome model: (n, horizon, 4) absolute action sequences -> (n, H, W, 3) uint8 images of their last states.
OutcomeFn = Callable[[np.ndarray], np.ndarray]


def steps_left(task: str, steps_taken: int) -> int | None:
    """Actions left in an episode of ``task`` (its default horizon), or None for a task the env does not know."""
    from lerobot_dough.envs.dough_env import known_tasks, task_horizon
    from lerobot_dough.envs.task_variants import is_variant_id

    if task not in known_tasks() and not is_variant_id(task):
        return None
    return max(task_horizon(task) - steps_taken, 1)


class RecedingHorizon:
    """Per-episode planning state: the steps taken and the last plan (see the module docstring)."""

    def __init__(self, config: CEMConfig, min_gain: float = 0.0) -> None:
        if min_gain < 0:
            raise ValueError(f"min_gain must be >= 0, got {min_gain}")
        self.config = config.validate()
        self.min_gain = float(min_gain)
        self._cems: dict[int, CEM] = {}
        self.reset()

    def reset(self) -> None:
        self.steps = 0
        #: The last decision's best sequence, its score and the image of its outcome (simulated or predicted).
        self.plan: np.ndarray | None = None
        self.last_score: float | None = None
        self.last_outcome: np.ndarray | None = None

    def _cem(self, horizon: int) -> CEM:
        if horizon not in self._cems:
            self._cems[horizon] = CEM(replace(self.config, horizon=horizon))
        return self._cems[horizon]

    def decide(
        self, task: str, current: np.ndarray, goal: np.ndarray, outcomes: OutcomeFn, rng: np.random.Generator
    ) -> np.ndarray:
        """The first action of the best sequence from the state with absolute gripper state ``current``, each
        sequence scored by the IoU of its outcome image (``outcomes``) against ``goal``."""
        left = steps_left(task, self.steps)
        horizon = self.config.horizon if left is None else min(self.config.horizon, left)
        low, high = planning_bounds()
        hold = np.tile(np.clip(np.asarray(current, np.float64), low, high), (horizon, 1))
        if self.plan is not None and len(self.plan) > 1:
            shifted = np.concatenate([self.plan[1:], self.plan[-1:]])
            mean = np.concatenate([shifted, np.repeat(shifted[-1:], horizon, axis=0)])[:horizon]
        else:
            mean = hold
        seeds = [mean] if np.array_equal(mean, hold) else [mean, hold]
        images: dict[bytes, np.ndarray] = {}

        def score(sequences: np.ndarray) -> np.ndarray:
            outs = outcomes(sequences)
            images.update((seq.tobytes(), img) for seq, img in zip(sequences, outs, strict=True))
            return outcome_scores(outs, goal)

        result = self._cem(horizon).plan(score, mean, rng, seeds=seeds)
        plan, best = result.actions, result.score
        hold_score = float(result.scores[len(seeds) - 1])  # hold is the last seed, scored first
        if best < hold_score + self.min_gain:
            plan, best = hold, hold_score
        self.plan = plan
        self.last_score = best
        self.last_outcome = images[plan.tobytes()]
        self.steps += 1
        return plan[0].astype(np.float32)
