"""The two policy metrics of thesis 6.3, computed from the IoU sequence of one attempt.

``ious[0]`` is the IoU of the start state s_0; ``ious[t]`` the IoU after the t-th action.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def _as_sequence(ious: Sequence[float]) -> np.ndarray:
    arr = np.asarray(ious, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"an IoU sequence must be a non-empty 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or arr.min() < 0.0 or arr.max() > 1.0:
        raise ValueError("IoU values must be finite and in [0, 1]")
    return arr


def last_improvement(ious: Sequence[float]) -> float:
    """IoU improvement of the last state s_H over s_0 (Table 6.3)."""
    arr = _as_sequence(ious)
    return float(arr[-1] - arr[0])


def best_improvement(ious: Sequence[float]) -> float:
    """Best IoU improvement over s_0 within the episode, s_0 included, so never negative (Table 6.4)."""
    arr = _as_sequence(ious)
    return float(arr.max() - arr[0])


@dataclass(frozen=True)
class AttemptResult:
    policy: str
    task: str
    attempt: int
    ious: tuple[float, ...]
    #: Wall time of each of the policy's decisions (seconds; empty where not measured).
    decision_seconds: tuple[float, ...] = ()

    @property
    def last(self) -> float:
        return last_improvement(self.ious)

    @property
    def best(self) -> float:
        return best_improvement(self.ious)


def mean_table(results: Sequence[AttemptResult], metric: str) -> dict[str, dict[str, float]]:
    """policy -> task -> mean of ``metric`` ("last" or "best") over attempts."""
    if metric not in {"last", "best"}:
        raise ValueError(f"metric must be 'last' or 'best', got {metric!r}")
    groups: dict[str, dict[str, list[float]]] = {}
    for r in results:
        groups.setdefault(r.policy, {}).setdefault(r.task, []).append(getattr(r, metric))
    return {p: {t: float(np.mean(v)) for t, v in tasks.items()} for p, tasks in groups.items()}


def improvement_band(results: Sequence[AttemptResult]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max IoU improvement over time across attempts of one (policy, task) (Fig. 6.8).

    Attempts of different lengths are padded with their last value (an episode that ended keeps its state).
    """
    if not results:
        raise ValueError("no attempts given")
    length = max(len(r.ious) for r in results)
    curves = np.stack(
        [np.pad(np.asarray(r.ious) - r.ious[0], (0, length - len(r.ious)), mode="edge") for r in results]
    )
    return curves.mean(axis=0), curves.min(axis=0), curves.max(axis=0)
