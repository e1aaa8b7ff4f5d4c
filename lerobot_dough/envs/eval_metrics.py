"""The dough metrics of an evaluation: IoU of the start state s_0, of the last state and of the best state.

LeRobot's ``lerobot-eval`` knows rewards and successes only (``avg_sum_reward``, ``avg_max_reward``,
``pc_success`` in ``eval_info.json``) and has no hook for an env's own metrics. ``DoughEnvConfig.create_envs``
therefore builds the vector env LeRobot would build, with an :class:`EpisodeMetricsRecorder` that follows every
episode's IoU through the infos the env returns. When LeRobot closes the env at the end of the evaluation, the
recorder logs one line per episode and the averages, and writes them to ``dough_metrics.json``
(docs/tasks.md, "What lerobot-eval reports").

An episode's IoU sequence is ``ious[0]`` = IoU(s_0) and ``ious[t]`` = IoU after the t-th action;
``improvement`` and ``best_improvement`` are the thesis's Table 6.3 and 6.4 metrics
(``lerobot_dough.reward.metrics``), so the numbers match ``lerobot-dough evaluate``'s tables.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from lerobot_dough.reward.metrics import best_improvement, last_improvement

logger = logging.getLogger(__name__)

#: File name of the metrics next to LeRobot's ``eval_info.json``.
METRICS_FILE = "dough_metrics.json"


def episode_metrics(ious: Sequence[float], episode_ix: int, seed: int | None) -> dict[str, Any]:
    """The per-episode entry of ``dough_metrics.json`` for one episode's IoU sequence (s_0 first)."""
    arr = [float(v) for v in ious]
    return {
        "episode_ix": episode_ix,
        "seed": seed,
        "steps": len(arr) - 1,
        "initial_iou": arr[0],
        "final_iou": arr[-1],
        # s_0 counts, as in Table 6.4: doing nothing scores the start state.
        "best_iou": max(arr),
        "improvement": last_improvement(arr),
        "best_improvement": best_improvement(arr),
        "ious": arr,
    }


def aggregate(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Averages over episodes, named like LeRobot's ``aggregated`` block (``avg_...``)."""
    keys = ("initial_iou", "final_iou", "best_iou", "improvement", "best_improvement")
    out: dict[str, Any] = {
        f"avg_{k}": float(np.mean([e[k] for e in episodes])) if episodes else float("nan") for k in keys
    }
    out["n_episodes"] = len(episodes)
    return out


@dataclass
class MetricsOutput:
    """Where and how much of a recorder's result goes out when its env closes."""

    #: JSON file to write; None: the metrics are only logged.
    path: Path | None = None
    #: Keep the first this many episodes: LeRobot runs whole batches and scores only the first ``n_episodes``.
    max_episodes: int | None = None
    #: Written into the file as ``env`` (task, episode length, modes), so that the file says what it measured.
    env: dict[str, Any] = field(default_factory=dict)


class EpisodeMetricsRecorder:
    """Follows the IoU of each sub-env's episode from vector-env resets and steps (LeRobot's rollout order).

    A rollout resets all sub-envs, then steps until each is done; like LeRobot, only the first episode of a
    sub-env after a reset counts (an autoreset episode that follows it is ignored). Episodes are committed in
    sub-env order at the next reset or at :meth:`finish`, so that ``episode_ix`` is LeRobot's episode index
    (batch by batch, sub-env by sub-env) and ``eval_episode_<ix>.mp4`` is its video.
    """

    def __init__(self, num_envs: int, autoreset_mode: AutoresetMode | str | None, output: MetricsOutput):
        self.num_envs = num_envs
        self.autoreset_mode = AutoresetMode(autoreset_mode) if autoreset_mode else AutoresetMode.NEXT_STEP
        self.output = output
        self.episodes: list[dict[str, Any]] = []
        self._ious: list[list[float] | None] = [None] * num_envs
        self._seeds: list[int | None] = [None] * num_envs
        self._open = [False] * num_envs

    # --- the vector env calls these ------------------------------------------------------------------------
    def on_reset(self, seed: int | Sequence[int | None] | None, info: dict[str, Any], options: Any) -> None:
        mask = np.ones(self.num_envs, bool)
        if isinstance(options, dict) and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"], bool)
        self._commit(mask)
        seeds = _env_seeds(seed, self.num_envs)
        for i in np.flatnonzero(mask):
            self._ious[i] = [_iou_of(info, i)]
            self._seeds[i] = seeds[i]
            self._open[i] = True

    def on_step(self, terminated: np.ndarray, truncated: np.ndarray, info: dict[str, Any]) -> None:
        done = np.logical_or(terminated, truncated)
        for i in range(self.num_envs):
            ious = self._ious[i]
            if not self._open[i] or ious is None:
                continue
            # SAME_STEP autoreset: the finished episode's last info sits in final_info, the main info is the
            # next episode's reset info.
            step_info = info["final_info"] if done[i] and self._same_step else info
            ious.append(_iou_of(step_info, i))
            if done[i]:
                self._open[i] = False

    def finish(self) -> dict[str, Any] | None:
        """Commit the open episodes, log them and write the file; None when nothing was recorded."""
        self._commit(np.ones(self.num_envs, bool))
        if not self.episodes:
            return None
        episodes = self.episodes
        if self.output.max_episodes is not None:
            episodes = episodes[: self.output.max_episodes]
        result = {"env": self.output.env, "per_episode": episodes, "aggregated": aggregate(episodes)}
        self.episodes = []
        self._log(result)
        if self.output.path is not None:
            try:
                self.output.path.parent.mkdir(parents=True, exist_ok=True)
                self.output.path.write_text(json.dumps(result, indent=2) + "\n")
            except OSError as exc:  # the evaluation itself succeeded: say so rather than lose eval_info.json
                logger.error("could not write the dough metrics to %s: %s", self.output.path, exc)
        return result

    # --- helpers --------------------------------------------------------------------------------------------
    @property
    def _same_step(self) -> bool:
        return self.autoreset_mode == AutoresetMode.SAME_STEP

    def _commit(self, mask: np.ndarray) -> None:
        # An episode with at least one step counts, finished or not (LeRobot also scores an episode it stopped at
        # its step limit).
        for i in np.flatnonzero(mask):
            ious = self._ious[i]
            if ious is not None and len(ious) > 1:
                self.episodes.append(episode_metrics(ious, len(self.episodes), self._seeds[i]))
            self._ious[i] = None
            self._open[i] = False

    def _log(self, result: dict[str, Any]) -> None:
        for e in result["per_episode"]:
            logger.info(
                "dough episode %d (seed %s): IoU s_0 %.3f -> final %.3f, best %.3f; improvement %+.3f (best %+.3f)",
                e["episode_ix"],
                e["seed"],
                e["initial_iou"],
                e["final_iou"],
                e["best_iou"],
                e["improvement"],
                e["best_improvement"],
            )
        agg = result["aggregated"]
        where = f"; written to {self.output.path}" if self.output.path is not None else ""
        logger.info(
            "dough metrics over %d episodes: final IoU %.3f, best IoU %.3f, improvement over s_0 %+.3f "
            "(best %+.3f)%s",
            agg["n_episodes"],
            agg["avg_final_iou"],
            agg["avg_best_iou"],
            agg["avg_improvement"],
            agg["avg_best_improvement"],
            where,
        )


def _iou_of(info: dict[str, Any], i: int) -> float:
    if "iou" not in info:
        raise KeyError("the dough env's info has no 'iou': is this vector env built from DoughEnv?")
    return float(np.asarray(info["iou"])[i])


def _env_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Per-sub-env seeds as gymnasium's vector envs hand them out (an int seeds sub-env i with seed + i)."""
    if seed is None:
        return [None] * n
    if isinstance(seed, int | np.integer):
        return [int(seed) + i for i in range(n)]
    return [None if s is None else int(s) for s in seed]


class _EpisodeMetricsMixin:
    """Records the dough metrics of a gymnasium vector env and reports them when it closes."""

    _dough_metrics: EpisodeMetricsRecorder

    def _init_metrics(self, output: MetricsOutput) -> None:
        vec: Any = self
        self._dough_metrics = EpisodeMetricsRecorder(vec.num_envs, vec.metadata.get("autoreset_mode"), output)

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = super().reset(seed=seed, options=options)  # type: ignore[misc]
        self._dough_metrics.on_reset(seed, info, options)
        return obs, info

    def step(self, actions: Any) -> Any:
        obs, reward, terminated, truncated, info = super().step(actions)  # type: ignore[misc]
        self._dough_metrics.on_step(terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        # LeRobot closes an env twice (after its task and at the end): report once, before the first close. An env
        # whose construction failed has no recorder yet (gymnasium's __del__ closes it all the same).
        recorder = getattr(self, "_dough_metrics", None)
        if recorder is not None and not getattr(self, "closed", True):
            recorder.finish()
        super().close(**kwargs)  # type: ignore[misc]

    @property
    def dough_metrics(self) -> EpisodeMetricsRecorder:
        return self._dough_metrics


class DoughSyncVectorEnv(_EpisodeMetricsMixin, gym.vector.SyncVectorEnv):
    """gymnasium's ``SyncVectorEnv`` (what LeRobot runs for one env or ``--eval.use_async_envs=false``)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], output: MetricsOutput, **kwargs: Any):
        super().__init__(env_fns, **kwargs)
        self._init_metrics(output)


class DoughAsyncVectorEnv(_EpisodeMetricsMixin, gym.vector.AsyncVectorEnv):
    """gymnasium's ``AsyncVectorEnv`` (LeRobot's default for several envs); the recorder runs in this process."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], output: MetricsOutput, **kwargs: Any):
        super().__init__(env_fns, **kwargs)
        self._init_metrics(output)
