"""The 8-task evaluation on a LeRobot robot (the real UR5 + Robotiq, or ``dough_sim``), thesis 6.3.

On the real cell an operator sets up every attempt by hand. The first attempt of a task stores its start image as
the task's *reference*; every later attempt writes an overlay of the reference on the live image (the operator
arranges the dough until they match) and records the mean pixel difference between the two start states
(Fig. 6.7). The policy then runs for the task's horizon; the IoU of every state comes from the same reward
pipeline as in simulation.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lerobot_dough.envs.episode import ActionSource
from lerobot_dough.reward.metrics import AttemptResult

log = logging.getLogger(__name__)


def start_state_error(reference: np.ndarray, current: np.ndarray) -> float:
    """Mean absolute pixel difference (0-255 scale, all channels) between two start images of equal size."""
    if reference.shape != current.shape:
        raise ValueError(f"reference {reference.shape} and current {current.shape} images differ in size")
    return float(np.mean(np.abs(reference.astype(np.int16) - current.astype(np.int16))))


def overlay(reference: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Half-transparent reference over the live image, for setting up an attempt."""
    return cv2.addWeighted(reference, 0.5, current, 0.5, 0.0)


class RobotEvaluation:
    """Runs attempts on one connected robot whose features are the dough robots' (see lerobot_dough.robots), with
    the one episode loop (``envs.episode.run_episode``) on a ``robots.episodes.RobotWorld``."""

    def __init__(
        self,
        robot: Any,
        output_dir: Path,
        confirm: Callable[[str], None] | None = None,
    ) -> None:
        from lerobot_dough.robots.episodes import RobotWorld

        self.robot = robot
        self.world = RobotWorld(robot)
        self.out = Path(output_dir)
        (self.out / "references").mkdir(parents=True, exist_ok=True)
        (self.out / "overlays").mkdir(parents=True, exist_ok=True)
        #: Called with a message once the overlay is written; blocks until the operator is ready.
        self.confirm = confirm
        self.start_errors: dict[str, list[float]] = {}

    def _prepare(self, task_id: str, attempt: int, seed: int) -> None:
        from lerobot_dough.envs.task_variants import get_task

        task = get_task(task_id)
        if hasattr(self.robot, "reset"):  # the simulated cell sets itself up; a real cell needs the operator
            self.robot.reset(task.layout, np.asarray(task.gripper, dtype=np.float32), seed)

    def run(self, source: ActionSource, task_id: str, attempt: int, seed: int) -> AttemptResult:
        from lerobot_dough.envs.episode import run_episode
        from lerobot_dough.envs.task_variants import get_task

        task = get_task(task_id)
        world = self.world
        world.goal, world.task = task.goal().astype(np.float32), task_id
        self._prepare(task_id, attempt, seed)
        start = world.observe()
        ref_path = self.out / "references" / f"{task_id}.png"
        if ref_path.is_file():
            reference = cv2.cvtColor(cv2.imread(str(ref_path)), cv2.COLOR_BGR2RGB)
            assert world.display is not None
            cv2.imwrite(
                str(self.out / "overlays" / f"{task_id}__{source.name}__{attempt}.png"),
                cv2.cvtColor(overlay(reference, world.display), cv2.COLOR_RGB2BGR),
            )
            if self.confirm is not None:
                self.confirm(f"set up '{task_id}' to match the overlay, then confirm")
                start = world.observe()
            self.start_errors.setdefault(task_id, []).append(start_state_error(reference, world.display))
        else:  # this attempt's start state becomes the task's reference
            cv2.imwrite(str(ref_path), cv2.cvtColor(world.display, cv2.COLOR_RGB2BGR))
        episode = run_episode(world, source, start, max_steps=task.horizon)
        return AttemptResult(
            policy=source.name,
            task=task_id,
            attempt=attempt,
            ious=tuple(episode.ious),
            decision_seconds=tuple(episode.decision_seconds),
        )

    def write_start_state_report(self) -> Path:
        """Fig. 6.7 (box plot per task) and the per-attempt errors as CSV."""
        from lerobot_dough.experiment.report import plot_start_state_error

        with (self.out / "start_state_errors.csv").open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["task", "attempt", "mean_pixel_error"])
            for task, errors in self.start_errors.items():
                for i, e in enumerate(errors):
                    writer.writerow([task, i, f"{e:.3f}"])
        path = self.out / "fig_6_7_start_state_error.png"
        errors = {t: e for t, e in self.start_errors.items() if e}
        if errors:
            plot_start_state_error(errors, path)
        return path
