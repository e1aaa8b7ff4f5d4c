"""``DoughSim``: the simulated dough cell (``lerobot_dough.sim.DoughCell``) behind LeRobot's ``Robot`` interface.

Features are exactly ``ur5_robotiq``'s (``lerobot_dough.robots.features``): action ``x, y, gamma, d`` (absolute),
observation the same state keys plus the display-size camera image under the same key. So recording,
teleoperation and evaluation run the same code on the simulated and the real cell.

Beyond the Robot API, for recorders and the game: ``reset(layout, gripper, seed)`` (new dough), ``set_goal`` /
``goal`` and ``iou()`` (IoU of the current image with the goal, through the same reward pipeline a real image
goes through), ``last_report`` (the simulator's ``MotionReport`` of the last action: clamped, contact, ...) and
``cell`` (the simulator itself, e.g. for ``snapshot()`` / ``restore()``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from functools import cached_property
from typing import Any

import numpy as np
from lerobot.lerobot_types import RobotAction, RobotObservation
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dough.robots.dough_sim.config_dough_sim import DoughSimConfig
from lerobot_dough.robots.features import (
    action_to_array,
    array_to_action,
    dough_action_features,
    dough_observation_features,
    policy_image,
)

logger = logging.getLogger(__name__)


class DoughSim(Robot):
    """The simulated cell as a robot."""

    config_class = DoughSimConfig
    name = "dough_sim"

    def __init__(self, config: DoughSimConfig) -> None:
        super().__init__(config)
        self.config = config
        self.cameras: dict[str, Any] = {}  # rendered, not a LeRobot camera (lerobot-record counts these)
        self._cell: Any = None
        self._goal: np.ndarray | None = None
        self.last_report: Any = None

    # --- features ---------------------------------------------------------------------------------------------
    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        return dough_observation_features(self.config.camera_key)

    @cached_property
    def action_features(self) -> dict[str, type]:
        return dough_action_features()

    @property
    def is_connected(self) -> bool:
        return self._cell is not None

    @property
    def is_calibrated(self) -> bool:
        return True  # the simulated camera is exact by construction

    def calibrate(self) -> None:
        """Nothing to calibrate."""

    def configure(self) -> None:
        """Nothing to configure."""

    def _load_calibration(self, fpath=None) -> None:
        """The simulated cell stores no calibration (a stray file is ignored)."""

    # --- connection -------------------------------------------------------------------------------------------
    def connect(self, calibrate: bool = True) -> None:
        if self._cell is not None:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        from lerobot_dough.sim import CellConfig, DoughCell

        cfg = CellConfig.preset(self.config.fidelity)  # type: ignore[arg-type]
        cfg = replace(
            cfg,
            device=self.config.device,
            randomize_lighting=self.config.randomize_appearance,
            randomize_colors=self.config.randomize_appearance,
            camera_noise_std=self.config.camera_noise_std,
        )
        self._cell = DoughCell(cfg, seed=self.config.seed)
        self._cell.reset(seed=self.config.seed)
        logger.info("%s connected (fidelity %s, device %s)", self, self.config.fidelity, self.config.device)

    def disconnect(self) -> None:
        if self._cell is None:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self._cell = None

    def _require(self) -> Any:
        if self._cell is None:
            raise DeviceNotConnectedError(f"{self} is not connected; run connect() first")
        return self._cell

    # --- Robot API --------------------------------------------------------------------------------------------
    def get_observation(self) -> RobotObservation:
        cell = self._require()
        obs: dict[str, Any] = array_to_action(cell.gripper_state)
        obs[self.config.camera_key] = cell.render_display()
        return obs

    def send_action(self, action: RobotAction) -> RobotAction:
        cell = self._require()
        arr = action_to_array(action)
        t0 = time.monotonic()
        report = cell.step(arr)
        self.last_report = report
        if report.clamped:
            logger.warning(
                "action clamped to the workspace: %s -> %s",
                arr.tolist(),
                np.round(report.executed, 4).tolist(),
            )
        if self.config.realtime:
            time.sleep(max(0.0, float(report.duration) - (time.monotonic() - t0)))
        return array_to_action(report.executed)

    # --- extras for recorders and the game ------------------------------------------------------------------
    @property
    def cell(self) -> Any:
        """The underlying ``DoughCell`` (connected robots only)."""
        return self._require()

    def reset(self, layout: Any = None, gripper: np.ndarray | None = None, seed: int | None = None) -> None:
        """Put new dough in the cell (``lerobot_dough.sim.DoughLayout``; default: one block) and move the gripper."""
        self._require().reset(layout, gripper, seed)

    def set_goal(self, goal: np.ndarray | None) -> None:
        """The goal relief used by ``iou()`` (None clears it)."""
        if goal is None:
            self._goal = None
            return
        from lerobot_dough.reward import validate_goal

        self._goal = validate_goal(np.asarray(goal, dtype=np.float32))

    @property
    def goal(self) -> np.ndarray | None:
        return None if self._goal is None else self._goal.copy()

    def iou(self, goal: np.ndarray | None = None) -> float:
        """IoU of the current (policy-size) camera image with ``goal`` (default: the goal set with set_goal)."""
        from lerobot_dough.reward import compute_reward

        goal = self._goal if goal is None else goal
        if goal is None:
            raise ValueError("no goal: pass one or call set_goal() first")
        image = policy_image(self._require().render_display())
        return float(compute_reward(image, goal).iou)
