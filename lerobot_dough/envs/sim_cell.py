"""The one stepping loop of the simulated cell: execute an absolute action, render, score against the goal.

The gym env, the ``dough_sim`` robot, the game's simulated cell and the scripted collection all drive
``lerobot_dough.sim.DoughCell`` through :class:`SimulatedCell`, so that the image a reward is computed from and
the reward itself (``reward.compute_reward``) come from one place.

Two camera set-ups, fixed per cell:

- ``display=False`` (env, collect): the policy image is rendered directly at ``POLICY_IMAGE_SIZE``;
- ``display=True`` (robot, game): the display image (``DISPLAY_IMAGE_HW``) is rendered and the policy image is
  its resize (same field of view, ``docs/design.md``), the way a real camera frame is processed.

Each observation renders exactly once: with camera noise every render draws from the cell's noise stream, so
the number of renders is part of a seeded run. ``observe=False`` skips the render (a robot renders when it is
asked for an observation, not after every action). The policy image of a display frame and the reward are
computed on first use only, so a caller that needs neither (the game's frames) pays nothing for them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from lerobot_dough.constants import POLICY_IMAGE_SIZE
from lerobot_dough.reward.goals import validate_goal
from lerobot_dough.reward.iou import RewardResult, compute_reward, resize_for_reward
from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout, MotionReport


def render_policy_camera(cell: Any) -> np.ndarray:
    """The policy camera's image of a ``DoughCell`` (128, 128, 3) or of every env of a ``BatchedDoughCell``
    (n, 128, 128, 3): the one render path of observations, shared by the env and the oracle's planning cell."""
    return cell.render(POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)


@dataclass(frozen=True)
class CellStep:
    """What the cell shows after a reset, a step or an observation.

    ``state`` is the absolute gripper state <x, y, gamma, d> (float32, as the cell holds it: not clipped to the
    action range). ``report`` is the simulator's report of the action that led here (None after a reset).
    Without an observation (``observe=False``) the images, the IoU and the mask are None.
    """

    state: np.ndarray
    report: MotionReport | None = None
    #: The display image (display cells only), RGB uint8.
    display: np.ndarray | None = None
    #: The policy image as rendered (policy-only cells); display cells derive it from ``display``.
    rendered: np.ndarray | None = None
    #: The goal relief the IoU is computed against (None: no goal, no reward).
    goal: np.ndarray | None = None

    @property
    def observed(self) -> bool:
        return self.display is not None or self.rendered is not None

    @property
    def clamped(self) -> bool:
        """Whether the cell clamped the action to its workspace (False after a reset)."""
        return bool(self.report is not None and self.report.clamped)

    @cached_property
    def image(self) -> np.ndarray | None:
        """The policy image (``POLICY_IMAGE_SIZE`` square, RGB uint8)."""
        if self.rendered is not None:
            return self.rendered
        if self.display is not None:
            return resize_for_reward(self.display, POLICY_IMAGE_SIZE)
        return None

    @cached_property
    def reward(self) -> RewardResult | None:
        """The reward pipeline's result for the policy image against the goal (None without either)."""
        if self.goal is None or self.image is None:
            return None
        return compute_reward(self.image, self.goal)

    @property
    def iou(self) -> float | None:
        """IoU of the policy image with the goal (the absolute reward), None without a goal or an image."""
        return None if self.reward is None else self.reward.iou

    @property
    def mask(self) -> np.ndarray | None:
        """The dough mask the IoU was computed from (bool, policy size)."""
        return None if self.reward is None else self.reward.mask


class SimulatedCell:
    """A ``DoughCell`` with its current goal: ``reset`` / ``step`` / ``observe`` return a :class:`CellStep`."""

    def __init__(self, cell: DoughCell, *, display: bool = False, goal: np.ndarray | None = None) -> None:
        self._cell = cell
        self._display = bool(display)
        self._goal: np.ndarray | None = None
        self._report: MotionReport | None = None
        self.set_goal(goal)

    @classmethod
    def create(
        cls, config: CellConfig | None = None, seed: int | None = None, *, display: bool = False
    ) -> SimulatedCell:
        """A new cell from ``config`` (default ``CellConfig()``), validated."""
        cfg = config if config is not None else CellConfig()
        return cls(DoughCell(cfg.validate(), seed=seed), display=display)

    @property
    def cell(self) -> DoughCell:
        """The simulator itself (``snapshot()`` / ``restore()``, ``cfg``, ground-truth masks)."""
        return self._cell

    @property
    def display(self) -> bool:
        """Whether observations render the display image (and derive the policy image from it)."""
        return self._display

    @property
    def goal(self) -> np.ndarray | None:
        return None if self._goal is None else self._goal.copy()

    def set_goal(self, goal: np.ndarray | None) -> None:
        """The goal relief that observations are scored against (None: no reward)."""
        self._goal = None if goal is None else validate_goal(goal)  # a float32 copy

    def reset(
        self,
        layout: DoughLayout | None = None,
        gripper: np.ndarray | None = None,
        seed: int | None = None,
        *,
        observe: bool = True,
    ) -> CellStep:
        """New dough (``DoughCell.reset``: default block, gripper above it); the goal is kept."""
        self._cell.reset(layout, gripper, seed)
        self._report = None
        return self.observe() if observe else self._unobserved()

    def step(self, action: np.ndarray | Mapping[str, float], *, observe: bool = True) -> CellStep:
        """Execute the absolute action <x, y, gamma, d> (or a robot's ``{x, y, gamma, d}`` dict: motion and
        settling); the cell clamps it to its workspace and says so in ``report.clamped``. ``DoughCell.step``
        validates it (``InvalidActionError`` for a malformed action), the one check on this path."""
        self._report = self._cell.step(action)
        return self.observe() if observe else self._unobserved()

    def observe(self, goal: np.ndarray | None = None) -> CellStep:
        """Render the cell now and score it against ``goal`` (default: the current goal)."""
        state = self._cell.gripper_state
        goal = self._goal if goal is None else validate_goal(goal)
        if self._display:
            return CellStep(state, self._report, display=self._cell.render_display(), goal=goal)
        return CellStep(state, self._report, rendered=render_policy_camera(self._cell), goal=goal)

    def _unobserved(self) -> CellStep:
        return CellStep(self._cell.gripper_state, self._report, goal=self._goal)
