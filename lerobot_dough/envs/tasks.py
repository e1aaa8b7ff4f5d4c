"""The 8 policy-evaluation tasks of thesis Table 6.2 as reproducible start states, goals and horizons.

Each task resembles one of the five game goals but isolates one key action, with the gripper placed close to the
dough (thesis 6.3). Start states are given as dough layouts (normalised image coordinates, resting on the table)
plus the gripper's absolute start state <x, y, gamma, d>; the goal is a named shape at a fixed x offset. Every
task carries a scripted reference solution (absolute actions) that reaches a clearly better IoU than its start
state in the simulator; docs/tasks.md shows the start states, goals and the scripted results.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_dough.constants import GOAL_NAMES, GOAL_WIDTH, TABLE_ROW_FRACTION
from lerobot_dough.reward.goals import make_goal
from lerobot_dough.sim.layout import DoughLayout, DoughPiece

Action = tuple[float, float, float, float]

#: Height of the table line in normalised image coordinates (pieces rest on it).
_T = TABLE_ROW_FRACTION


@dataclass(frozen=True)
class EvalTask:
    """One evaluation task: start layout + gripper start, goal shape + offset, horizon, reference script."""

    task_id: str  #: snake-case id, e.g. "place_r"
    number: int  #: row of thesis Table 6.2
    title: str  #: name in Table 6.2, e.g. "Place R"
    layout: DoughLayout
    gripper: Action  #: absolute start state <x, y, gamma, d>
    goal_name: str
    goal_offset: float
    horizon: int  #: episode length H (10 or 50 steps)
    description: str  #: the crucial actions (Table 6.2)
    script: tuple[Action, ...]  #: scripted absolute actions solving the task (at most ``horizon``)

    def __post_init__(self) -> None:
        if self.goal_name not in GOAL_NAMES:
            raise ValueError(f"task {self.task_id}: unknown goal {self.goal_name!r}")
        if self.horizon < 1 or len(self.script) > self.horizon:
            raise ValueError(
                f"task {self.task_id}: script of {len(self.script)} steps exceeds horizon {self.horizon}"
            )
        make_goal(self.goal_name, GOAL_WIDTH, self.goal_offset)  # raises if the offset is out of bounds

    def goal(self, width: int = GOAL_WIDTH) -> np.ndarray:
        """The task's goal relief vector at ``width`` columns."""
        return make_goal(self.goal_name, width, self.goal_offset)

    @property
    def gym_name(self) -> str:
        """Registered gymnasium id, e.g. ``gym_dough/PlaceR-v0``."""
        return f"gym_dough/{''.join(p.capitalize() for p in self.task_id.split('_'))}-v0"


def _block(center_x: float, width: float = 0.27, height: float = 0.15) -> DoughPiece:
    return DoughPiece.rectangle(center_x, width, height)


def _slab_with_bump(center_x: float) -> DoughPiece:
    """A low slab with a raised hump on top (the Smooth task's surface elevation)."""
    half, h, bump_half, bump_h = 0.18, 0.075, 0.08, 0.09
    pts = [
        (center_x - half, _T),
        (center_x + half, _T),
        (center_x + half, _T - h),
        (center_x + bump_half, _T - h),
        (center_x + 0.6 * bump_half, _T - h - bump_h),
        (center_x - 0.6 * bump_half, _T - h - bump_h),
        (center_x - bump_half, _T - h),
        (center_x - half, _T - h),
    ]
    return DoughPiece.from_points(pts)


_TASKS: tuple[EvalTask, ...] = (
    EvalTask(
        task_id="place_r",
        number=1,
        title="Place R",
        layout=DoughLayout.of(_block(0.32)),
        gripper=(0.32, 0.45, 0.0, 1.0),
        goal_name="block",
        goal_offset=0.2,
        horizon=10,
        description="Pick and place to the right: grip the block, lift it, carry it right and release it.",
        script=(
            (0.32, 0.745, 0.0, 1.0),
            (0.32, 0.745, 0.0, 0.55),
            (0.32, 0.62, 0.0, 0.55),
            (0.70, 0.62, 0.0, 0.55),
            (0.70, 0.745, 0.0, 0.55),
            (0.70, 0.745, 0.0, 1.0),
            (0.70, 0.45, 0.0, 1.0),
        ),
    ),
    EvalTask(
        task_id="place_l",
        number=2,
        title="Place L",
        layout=DoughLayout.of(_block(0.68)),
        gripper=(0.68, 0.45, 0.0, 1.0),
        goal_name="block",
        goal_offset=-0.2,
        horizon=10,
        description="Pick and place to the left: grip the block, lift it, carry it left and release it.",
        script=(
            (0.68, 0.745, 0.0, 1.0),
            (0.68, 0.745, 0.0, 0.55),
            (0.68, 0.62, 0.0, 0.55),
            (0.30, 0.62, 0.0, 0.55),
            (0.30, 0.745, 0.0, 0.55),
            (0.30, 0.745, 0.0, 1.0),
            (0.30, 0.45, 0.0, 1.0),
        ),
    ),
    EvalTask(
        task_id="dent",
        number=3,
        title="Dent",
        layout=DoughLayout.of(_block(0.5)),
        gripper=(0.5, 0.5, 0.0, 0.0),
        goal_name="dent",
        goal_offset=0.0,
        horizon=10,
        description="Lower the closed gripper into the middle of the block to make a dent, then lift it.",
        script=((0.5, 0.67, 0.0, 0.0), (0.5, 0.45, 0.0, 0.0)),
    ),
    EvalTask(
        task_id="cut",
        number=4,
        title="Cut",
        layout=DoughLayout.of(_block(0.5)),
        gripper=(0.6, 0.55, 0.0, 0.0),
        goal_name="split",
        goal_offset=0.0,
        horizon=10,
        description="Move the closed gripper (a blade) left over the middle and lower it to cut the block in two.",
        script=((0.5, 0.55, 0.0, 0.0), (0.5, 0.75, 0.0, 0.0), (0.5, 0.45, 0.0, 0.0)),
    ),
    EvalTask(
        task_id="smooth",
        number=5,
        title="Smooth",
        layout=DoughLayout.of(_slab_with_bump(0.5)),
        gripper=(0.5, 0.5, 1.0, 0.0),
        goal_name="smooth",
        goal_offset=0.0,
        horizon=10,
        description="Lower the turned gripper (one wide tool) onto the hump to flatten the surface elevation.",
        script=((0.5, 0.655, 1.0, 0.0), (0.5, 0.45, 1.0, 0.0)),
    ),
    EvalTask(
        task_id="push",
        number=6,
        title="Push",
        layout=DoughLayout.of(_block(0.5, width=0.31, height=0.125)),
        gripper=(0.5, 0.55, 0.0, 1.0),
        goal_name="block",
        goal_offset=0.0,
        horizon=10,
        description="Straddle the wide block with the open gripper and push both sides in to shrink it.",
        script=(
            (0.5, 0.745, 0.0, 1.0),
            (0.5, 0.745, 0.0, 0.75),
            (0.5, 0.745, 0.0, 1.0),
            (0.5, 0.45, 0.0, 1.0),
        ),
    ),
    EvalTask(
        task_id="merge",
        number=7,
        title="Merge",
        layout=DoughLayout.of(_block(0.27, width=0.135), _block(0.73, width=0.135)),
        gripper=(0.15, 0.72, 0.0, 0.0),
        goal_name="block",
        goal_offset=0.0,
        horizon=50,
        description="Push the two pieces together into one block in the middle.",
        script=(
            (0.15, 0.74, 0.0, 0.0),
            (0.34, 0.74, 0.0, 0.0),
            (0.34, 0.45, 0.0, 0.0),
            (0.85, 0.45, 0.0, 0.0),
            (0.85, 0.74, 0.0, 0.0),
            (0.66, 0.74, 0.0, 0.0),
            (0.66, 0.45, 0.0, 0.0),
        ),
    ),
    EvalTask(
        task_id="snail",
        number=8,
        title="Snail",
        layout=DoughLayout.of(_block(0.5, width=0.42, height=0.095)),
        gripper=(0.62, 0.45, 0.0, 0.0),
        goal_name="snail",
        goal_offset=0.0,
        horizon=50,
        description="Form the rectangular slab into a snail: press the right part flat into the foot with the "
        "turned gripper, heap the left part up into the shell.",
        script=((0.62, 0.45, 1.0, 0.0), (0.62, 0.705, 1.0, 0.0), (0.62, 0.45, 1.0, 0.0)),
    ),
)

#: The evaluation tasks keyed by id, in the order of Table 6.2.
EVAL_TASKS: dict[str, EvalTask] = {t.task_id: t for t in _TASKS}
