"""``DoughSim``: the simulated dough cell (``lerobot_dough.sim.DoughCell``) behind LeRobot's ``Robot`` interface.

Features are exactly ``ur5_robotiq``'s (``lerobot_dough.robots.features``): action ``x, y, gamma, d`` (absolute),
observation the same state keys plus the display-size camera image under the same key. So recording,
teleoperation and evaluation run the same code on the simulated and the real cell.

The cell is stepped and scored by ``lerobot_dough.envs.sim_cell.SimulatedCell``, as the env and the game step
it, with the display camera: the policy image is the resize of the display frame, as for the real camera.
Actions only move the cell; it renders when an observation is asked for.

``--robot.task=<task>`` starts the cell as that task starts: an evaluation task id (``dent``, ``place_r``, ...;
``lerobot_dough.envs.tasks``) or a held-out variant id (``dent@test_...``; ``lerobot_dough.envs.task_variants``)
puts its dough and gripper in place and sets its goal; a goal name (``block``,
``goal_snail``, ...) sets that goal (at offset 0) on the default block. The policy gets its goal from
LeRobot's ``--task`` (``lerobot-rollout``), not from the robot.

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
from typing import TYPE_CHECKING, Any

import numpy as np
from lerobot.lerobot_types import RobotAction, RobotObservation
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dough.robots.dough_sim.config_dough_sim import DoughSimConfig
from lerobot_dough.robots.features import (
    dough_action_features,
    dough_dict_from_robot_dict,
    dough_observation_features,
    robot_action_dict,
)
from lerobot_dough.robots.observation_hub import publish

if TYPE_CHECKING:
    from lerobot_dough.envs.sim_cell import SimulatedCell

logger = logging.getLogger(__name__)


class DoughSim(Robot):
    """The simulated cell as a robot."""

    config_class = DoughSimConfig
    name = "dough_sim"

    def __init__(self, config: DoughSimConfig) -> None:
        super().__init__(config)
        self.config = config
        self.cameras: dict[str, Any] = {}  # rendered, not a LeRobot camera (lerobot-record counts these)
        self._sim: SimulatedCell | None = None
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
        return self._sim is not None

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
        if self._sim is not None:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        from lerobot_dough.envs.sim_cell import SimulatedCell
        from lerobot_dough.sim import CellConfig, DoughCell

        cfg = CellConfig.preset(self.config.fidelity)  # type: ignore[arg-type]
        cfg = replace(
            cfg,
            device=self.config.device,
            randomize_lighting=self.config.randomize_appearance,
            randomize_colors=self.config.randomize_appearance,
            camera_noise_std=self.config.camera_noise_std,
        )
        self._sim = SimulatedCell(DoughCell(cfg, seed=self.config.seed), display=True)
        self._start_task()
        logger.info("%s connected (fidelity %s, device %s)", self, self.config.fidelity, self.config.device)

    def disconnect(self) -> None:
        if self._sim is None:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self._sim = None

    def _require(self) -> SimulatedCell:
        if self._sim is None:
            raise DeviceNotConnectedError(f"{self} is not connected; run connect() first")
        return self._sim

    # --- Robot API --------------------------------------------------------------------------------------------
    def get_observation(self) -> RobotObservation:
        seen = self._require().observe(self._goal)
        if seen.iou is not None and self.config.task is not None:
            # What a rollout of --robot.task achieves, step by step (a real cell has no such measurement).
            logger.info("%s IoU with the goal: %.6f", self, seen.iou)
        obs: dict[str, Any] = robot_action_dict(seen.state)
        obs[self.config.camera_key] = seen.display
        publish(self, obs)  # the game teleoperator shows it (lerobot-record / lerobot-teleoperate)
        return obs

    def send_action(self, action: RobotAction) -> RobotAction:
        sim = self._require()
        t0 = time.monotonic()
        # the cell validates the action, once; here only the key names are read
        report = sim.step(dough_dict_from_robot_dict(action), observe=False).report
        self.last_report = report
        if report.clamped:
            logger.warning(
                "action clamped to the workspace: %s -> %s",
                report.commanded.tolist(),
                np.round(report.executed, 4).tolist(),
            )
        if self.config.realtime:
            time.sleep(max(0.0, float(report.duration) - (time.monotonic() - t0)))
        return robot_action_dict(report.executed)

    def _start_task(self) -> None:
        """The start state of ``config.task`` (an evaluation task: its dough, gripper and goal; a goal name: the
        default block and that goal), or the default block without a goal."""
        from lerobot_dough.envs.dough_env import task_goal
        from lerobot_dough.envs.task_variants import get_task, is_task_id

        sim, task = self._require(), self.config.task
        if task is not None and is_task_id(task):  # a practised task or a held-out variant (place_r@test_...)
            spec = get_task(task)
            sim.reset(
                spec.layout, np.asarray(spec.gripper, dtype=np.float64), self.config.seed, observe=False
            )
        else:
            sim.reset(seed=self.config.seed, observe=False)
        self.set_goal(None if task is None else task_goal(task))

    # --- extras for recorders and the game ------------------------------------------------------------------
    @property
    def cell(self) -> Any:
        """The underlying ``DoughCell`` (connected robots only)."""
        return self._require().cell

    def reset(self, layout: Any = None, gripper: np.ndarray | None = None, seed: int | None = None) -> None:
        """Put new dough in the cell (``lerobot_dough.sim.DoughLayout``; default: one block) and move the gripper."""
        self._require().reset(layout, gripper, seed, observe=False)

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
        goal = self._goal if goal is None else goal
        if goal is None:
            raise ValueError("no goal: pass one or call set_goal() first")
        return float(self._require().observe(goal).iou)
