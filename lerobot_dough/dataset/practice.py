"""Practice episodes: the evaluation tasks' kind of start state, shifted, for collection.

The game's sessions reshape one piece of dough through the five goals in order, with the gripper wherever the
last goal left it. The evaluation tasks (thesis Table 6.2) start instead from a fresh piece placed next to the
gripper, one key action away from the goal. A collection of game sessions alone hardly visits such states, so a
policy trained on it meets them for the first time at evaluation. A practice episode is a task's start state
with the whole scene (dough, gripper and goal) shifted sideways by a random amount and the gripper's height
jittered, played by the same demonstrator. Every other round of the 8 tasks the player comes straight down
when the gripper already hangs over the dough (``PlayerProfile.shortcuts``) instead of lifting it first: the
tasks start that way, and a critic trained on both can tell which pays, where AWR can only re-weight actions the
data holds (docs/results/log.md, "2026-12-22 07:45: where the policies fail at Place R"). Every other pair of
rounds the player carries lifted dough over in two moves (``PlayerProfile.carry_hops``). The evaluation itself
keeps the tasks' exact, unshifted start states and start-state seeds no collection uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    GOAL_WIDTH,
    PRACTICE_BORDER,
    PRACTICE_MAX_LIFT,
    PRACTICE_MAX_SHIFT,
)
from lerobot_dough.envs.tasks import EVAL_TASKS, EvalTask
from lerobot_dough.reward.goals import make_goal, offset_bounds
from lerobot_dough.sim.layout import DoughLayout, DoughPiece

#: Largest sideways shift of a practice scene (normalised image widths).
MAX_SHIFT: float = PRACTICE_MAX_SHIFT
#: Largest change of the gripper's start height (normalised image heights).
MAX_LIFT: float = PRACTICE_MAX_LIFT
#: Pieces keep at least this distance from the image borders.
BORDER: float = PRACTICE_BORDER


@dataclass(frozen=True)
class PracticeStart:
    """One practice episode's start: the task it imitates, the dough, the gripper and the goal."""

    task: EvalTask
    shift: float  #: sideways shift of the whole scene
    layout: DoughLayout
    gripper: np.ndarray  #: absolute <x, y, gamma, d>
    goal_offset: float
    shortcuts: bool = False  #: the player comes straight down from the start (``PlayerProfile.shortcuts``)
    carry_hops: int = 1  #: moves a carry takes (``PlayerProfile.carry_hops``)

    def goal(self, width: int = GOAL_WIDTH) -> np.ndarray:
        return make_goal(self.task.goal_name, width, self.goal_offset)


def practice_task(index: int) -> EvalTask:
    """The task that practice episode ``index`` imitates: the tasks in the order of Table 6.2, in turn."""
    tasks = tuple(EVAL_TASKS.values())
    return tasks[index % len(tasks)]


def _shift_range(task: EvalTask) -> tuple[float, float]:
    """The shifts that keep every piece inside the image and the goal inside its offset bounds."""
    xs = np.concatenate([piece.points[:, 0] for piece in task.layout.pieces])
    low, high = offset_bounds(task.goal_name)
    lo = max(-MAX_SHIFT, BORDER - float(xs.min()), low - task.goal_offset)
    hi = min(MAX_SHIFT, 1.0 - BORDER - float(xs.max()), high - task.goal_offset)
    return lo, hi


def practice_start(index: int, rng: np.random.Generator) -> PracticeStart:
    """Practice episode ``index``'s start state: its task's start, shifted by a draw of ``rng``."""
    task = practice_task(index)
    lo, hi = _shift_range(task)
    shift = float(rng.uniform(lo, hi)) if hi > lo else 0.0
    layout = DoughLayout.of(
        *(DoughPiece.from_points(piece.points + np.array([shift, 0.0])) for piece in task.layout.pieces)
    )
    gripper = np.asarray(task.gripper, dtype=np.float64).copy()
    gripper[0] += shift
    gripper[1] += float(rng.uniform(-MAX_LIFT, MAX_LIFT))
    gripper = np.clip(gripper, ABS_ACTION_LOW, ABS_ACTION_HIGH)
    shortcuts = (index // len(EVAL_TASKS)) % 2 == 1
    hops = 2 if (index // (2 * len(EVAL_TASKS))) % 2 == 1 else 1  # every other pair of rounds
    return PracticeStart(task, shift, layout, gripper, task.goal_offset + shift, shortcuts, hops)
