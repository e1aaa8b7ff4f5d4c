"""The cross-entropy method over action sequences <x, y, gamma, d>, with gamma a categorical variable.

Each iteration samples ``candidates`` sequences of ``horizon`` actions: x, y and d from a per-step Gaussian
(clipped to the action bounds), gamma from a per-step categorical distribution over ``GAMMA_VALUES``. The
``elites`` best-scoring sequences refit the Gaussians (mean and standard deviation, never below ``min_std``) and
the categorical probabilities (their gamma frequencies, mixed with a little of the uniform distribution so that
no orientation is ruled out for good). CEM ranks the candidates, so any score works that orders outcomes well,
also one that is flat over large parts of the action space (an IoU of 0 wherever the dough misses the goal).

The best sequence seen in any iteration is returned, and callers can seed the search with their own sequences
(the previous plan shifted by one step, "hold still"): with those among the candidates, the result is never
worse than them under the score.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    ACTION_DIM,
    GAMMA_INDEX,
    GAMMA_VALUES,
    TABLE_ROW_FRACTION,
)

#: Score function: (n, horizon, 4) absolute action sequences -> (n,) scores, higher is better.
ScoreFn = Callable[[np.ndarray], np.ndarray]

#: Indices of the continuous action components (x, y, d).
CONTINUOUS = tuple(i for i in range(ACTION_DIM) if i != GAMMA_INDEX)


def planning_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Bounds of planned absolute actions: the action box, with y at most the table row (the cell clamps lower
    targets to the table anyway, so sampling below it would only repeat the same action)."""
    low, high = ABS_ACTION_LOW.astype(np.float64), ABS_ACTION_HIGH.astype(np.float64)
    high[1] = TABLE_ROW_FRACTION
    return low, high


@dataclass
class CEMConfig:
    #: Candidate sequences per iteration.
    candidates: int = 16
    #: Actions per sequence.
    horizon: int = 2
    #: Sampling-and-refitting rounds per decision.
    iterations: int = 2
    #: Best candidates that refit the distribution.
    elites: int = 4
    #: Initial standard deviation of x, y (normalised image units) and d about the initial mean.
    init_std_xy: float = 0.15
    init_std_d: float = 0.4
    #: Floor of the refitted standard deviations.
    min_std: float = 0.02
    #: Initial probability of the initial mean's gamma (the rest is shared by the other orientations).
    gamma_keep: float = 0.6
    #: Weight of the uniform distribution mixed into the refitted gamma probabilities.
    gamma_floor: float = 0.1

    def validate(self) -> CEMConfig:
        if self.candidates < 2 or self.horizon < 1 or self.iterations < 1:
            raise ValueError(
                "CEM needs candidates >= 2, horizon >= 1 and iterations >= 1, got "
                f"{self.candidates}, {self.horizon} and {self.iterations}"
            )
        if not 1 <= self.elites <= self.candidates:
            raise ValueError(f"elites must be in [1, candidates={self.candidates}], got {self.elites}")
        if min(self.init_std_xy, self.init_std_d) <= 0 or self.min_std < 0:
            raise ValueError("CEM standard deviations must be positive (min_std >= 0)")
        if not 0.0 < self.gamma_keep <= 1.0 or not 0.0 <= self.gamma_floor <= 1.0:
            raise ValueError(
                f"gamma_keep must be in (0, 1] and gamma_floor in [0, 1], got {self.gamma_keep}, "
                f"{self.gamma_floor}"
            )
        return self

    @property
    def budget(self) -> str:
        """``candidates x horizon x iterations``, as the reports print it."""
        return f"{self.candidates} x {self.horizon} x {self.iterations}"

    @property
    def evaluations(self) -> int:
        """Sequences scored per decision."""
        return self.candidates * self.iterations


@dataclass(frozen=True)
class PlanResult:
    """The best sequence found, its score and the score of every sequence tried (in sampling order)."""

    actions: np.ndarray  #: (horizon, 4) absolute actions
    score: float
    scores: np.ndarray  #: (iterations * candidates,)


def _gamma_codes(gammas: np.ndarray) -> np.ndarray:
    """gamma values (rounded) -> indices into GAMMA_VALUES."""
    values = np.asarray(GAMMA_VALUES)
    return np.abs(np.round(gammas)[..., None] - values).argmin(axis=-1)


class CEM:
    """Cross-entropy method over absolute action sequences (see the module docstring)."""

    def __init__(self, config: CEMConfig | None = None, bounds: tuple[np.ndarray, np.ndarray] | None = None):
        self.config = (config or CEMConfig()).validate()
        low, high = bounds if bounds is not None else planning_bounds()
        self.low, self.high = np.asarray(low, np.float64), np.asarray(high, np.float64)

    def plan(
        self,
        score: ScoreFn,
        mean: np.ndarray,
        rng: np.random.Generator,
        seeds: list[np.ndarray] | None = None,
    ) -> PlanResult:
        """Maximise ``score`` over (horizon, 4) sequences, starting from the per-step ``mean`` (its gamma is the
        favoured orientation of each step). ``seeds`` are whole sequences scored in the first iteration."""
        cfg = self.config
        mean = np.asarray(mean, dtype=np.float64)
        if mean.shape != (cfg.horizon, ACTION_DIM):
            raise ValueError(f"mean must have shape ({cfg.horizon}, {ACTION_DIM}), got {mean.shape}")
        mean = np.clip(mean, self.low, self.high)
        cont = list(CONTINUOUS)
        mu = mean[:, cont].copy()
        std = np.empty_like(mu)
        std[:] = [cfg.init_std_xy if i != 3 else cfg.init_std_d for i in cont]
        n_gamma = len(GAMMA_VALUES)
        probs = np.full((cfg.horizon, n_gamma), (1.0 - cfg.gamma_keep) / max(n_gamma - 1, 1))
        probs[np.arange(cfg.horizon), _gamma_codes(mean[:, GAMMA_INDEX])] = cfg.gamma_keep
        probs /= probs.sum(axis=1, keepdims=True)
        fixed = [np.clip(np.asarray(s, np.float64), self.low, self.high) for s in (seeds or [])]
        if any(s.shape != mean.shape for s in fixed):
            raise ValueError(f"seed sequences must have shape {mean.shape}")
        pool = np.empty((0, cfg.horizon, ACTION_DIM))
        pool_scores = np.empty(0)
        all_scores = []
        for it in range(cfg.iterations):
            samples = self._sample(mu, std, probs, rng)
            if it == 0 and fixed:
                head = fixed[: cfg.candidates]
                samples[: len(head)] = np.stack(head)
            scores = np.asarray(score(samples), dtype=np.float64)
            if scores.shape != (cfg.candidates,):
                raise ValueError(f"score returned shape {scores.shape}, expected ({cfg.candidates},)")
            all_scores.append(scores)
            # The elites of earlier iterations compete again without being re-scored, so the best sequence
            # found so far is never lost.
            pool = np.concatenate([pool, samples])
            pool_scores = np.concatenate([pool_scores, scores])
            order = np.argsort(-pool_scores, kind="stable")[: cfg.elites]
            pool, pool_scores = pool[order], pool_scores[order]
            mu = pool[:, :, cont].mean(axis=0)
            std = np.maximum(pool[:, :, cont].std(axis=0), cfg.min_std)
            codes = _gamma_codes(pool[:, :, GAMMA_INDEX])  # (elites, horizon)
            counts = np.stack([np.bincount(c, minlength=n_gamma) for c in codes.T])
            probs = (1.0 - cfg.gamma_floor) * counts / counts.sum(
                axis=1, keepdims=True
            ) + cfg.gamma_floor / n_gamma
        return PlanResult(
            actions=pool[0].copy(), score=float(pool_scores[0]), scores=np.concatenate(all_scores)
        )

    def _sample(
        self, mu: np.ndarray, std: np.ndarray, probs: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        cfg = self.config
        out = np.empty((cfg.candidates, cfg.horizon, ACTION_DIM))
        cont = list(CONTINUOUS)
        out[:, :, cont] = mu + std * rng.standard_normal((cfg.candidates, *mu.shape))
        values = np.asarray(GAMMA_VALUES, dtype=np.float64)
        cum = np.cumsum(probs, axis=1)
        u = rng.random((cfg.candidates, cfg.horizon, 1))
        out[:, :, GAMMA_INDEX] = values[np.minimum((u > cum).sum(axis=2), len(values) - 1)]
        return np.clip(out, self.low, self.high)
