"""``UR5Robotiq``: the real dough cell as a LeRobot ``Robot`` (``--robot.type=ur5_robotiq``), without ROS.

Action and observation follow ``lerobot_dough.robots.features`` (identical to ``dough_sim``): the action is the
absolute ``<x, y, gamma, d>`` (thesis 4.1.1), the observation the display-size camera image plus the measured
absolute state. ``send_action``:

1. validates the action (NaN/inf, gamma in {-1, 0, 1}; ``ValueError`` naming the problem);
2. clamps x, y to the normalised workspace and d to [0, 1], maps (x, y) to the working plane (pixel ray through
   the intrinsics, into the base frame, intersected with the y/z plane at ``plane_x_m``), clamps the point to
   the metric workspace and reports every clamp (log warning + ``last_command``); the returned action is the
   one actually sent, re-projected into the image;
3. starts the gripper, runs a time-bounded ``moveL`` (tool down, turned by gamma) that watches for protective
   stops, then waits for the fingers.

Nothing moves before ``connect()`` succeeded and the camera calibration is loaded. ``emergency_stop()`` stops arm
and fingers and latches until ``reset_emergency_stop()``. Ctrl-C, SIGTERM or SIGHUP during a move stops the arm and the
fingers, also in a process started with SIGINT ignored (``signals.StopSignalsWhileConnected``); ``disconnect()``
(also from ``with robot:``) stops both again and defers these signals until every link is closed.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from lerobot.cameras import Camera, make_cameras_from_configs
from lerobot.lerobot_types import RobotAction, RobotObservation
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_dough.actions import as_action
from lerobot_dough.constants import DISPLAY_IMAGE_HW, GAMMA_INDEX
from lerobot_dough.robots.calibration import CameraCalibration, TagDetector, collect_views, solve_base_camera
from lerobot_dough.robots.errors import (
    CalibrationError,
    EmergencyStopActiveError,
    NotCalibratedError,
    RobotSafetyError,
)
from lerobot_dough.robots.features import (
    dough_action_features,
    dough_observation_features,
    robot_action_dict,
    vector_from_robot_dict,
)
from lerobot_dough.robots.geometry import (
    CameraIntrinsics,
    ImageCrop,
    PlaneMapper,
    make_transform,
    nearest_gamma,
    pose_to_transform,
    rot_z,
    rotvec_to_matrix,
    tool_rotation,
    transform_to_pose,
)
from lerobot_dough.robots.observation_hub import publish
from lerobot_dough.robots.ur5_robotiq.arm import ArmBackend, RTDEArmBackend, URArm
from lerobot_dough.robots.ur5_robotiq.config_ur5_robotiq import UR5RobotiqConfig
from lerobot_dough.robots.ur5_robotiq.robotiq_modbus import GripperMode, Robotiq3FGripper
from lerobot_dough.robots.ur5_robotiq.signals import StopSignalsWhileConnected, deferred_signals

logger = logging.getLogger(__name__)


@dataclass
class CommandReport:
    """What ``send_action`` did with one action."""

    requested: np.ndarray  # validated action as given
    sent: np.ndarray  # the action actually executed (after clamping), normalised
    pose: list[float]  # the TCP pose commanded with moveL
    gripper_position: int  # the finger position commanded (0 open .. 255 closed)
    clamped: bool
    reasons: list[str] = field(default_factory=list)


class UR5Robotiq(Robot):
    """UR5 + Robotiq 3-Finger (pinch mode) + side-view camera."""

    config_class = UR5RobotiqConfig
    name = "ur5_robotiq"

    def __init__(
        self,
        config: UR5RobotiqConfig,
        *,
        arm_backend: ArmBackend | None = None,
        gripper: Robotiq3FGripper | None = None,
        cameras: dict[str, Camera] | None = None,
    ) -> None:
        self.camera_calibration: CameraCalibration | None = None
        self.mapper: PlaneMapper | None = None
        super().__init__(config)  # loads the calibration file if present (our _load_calibration)
        self.config = config
        backend = arm_backend or RTDEArmBackend(config.robot_ip, config.rtde_frequency)
        self.arm = URArm(
            backend,
            speed=config.speed_m_s,
            acceleration=config.acceleration_m_s2,
            stop_deceleration=config.stop_deceleration_m_s2,
            call_timeout_s=config.call_timeout_s,
            connect_timeout_s=config.connect_timeout_s,
            motion_timeout_margin_s=config.motion_timeout_margin_s,
        )
        self.gripper = gripper or Robotiq3FGripper(
            config.gripper_host,
            config.gripper_port,
            unit_id=config.gripper_unit_id,
            write_address=config.gripper_write_address,
            read_address=config.gripper_read_address,
            timeout_s=config.gripper_timeout_s,
            status_function=config.gripper_status_function,
        )
        self.cameras = cameras if cameras is not None else make_cameras_from_configs(config.cameras)
        cam_cfg = config.cameras[config.camera_key]
        self.intrinsics = CameraIntrinsics(
            config.camera_fx,
            config.camera_fy,
            config.camera_cx,
            config.camera_cy,
            int(cam_cfg.width),
            int(cam_cfg.height),
            tuple(config.camera_dist),
        )
        self.crop = (
            ImageCrop(*config.crop)
            if config.crop
            else ImageCrop.centered(self.intrinsics.width, self.intrinsics.height)
        )
        self.tool_down = rotvec_to_matrix(config.tool_down_rotvec)
        self.T_ee_tag = make_transform(rotvec_to_matrix(config.tag_rotvec), config.tag_offset_m)
        self._connected = False
        self._estopped = False
        self._signals = StopSignalsWhileConnected()
        self.last_command: CommandReport | None = None
        if self.camera_calibration is not None:
            self._build_mapper()

    # --- calibration storage (replaces LeRobot's motor-calibration format) --------------------------------------
    def _load_calibration(self, fpath: Path | None = None) -> None:
        fpath = self.calibration_fpath if fpath is None else fpath
        self.camera_calibration = CameraCalibration.load(fpath)
        self.calibration = {}
        if getattr(self, "intrinsics", None) is not None:
            self._build_mapper()

    def _save_calibration(self, fpath: Path | None = None) -> None:
        if self.camera_calibration is None:
            raise NotCalibratedError("no calibration to save")
        self.camera_calibration.save(self.calibration_fpath if fpath is None else fpath)

    def _build_mapper(self) -> None:
        assert self.camera_calibration is not None
        stored = self.camera_calibration.camera_intrinsics
        if stored != self.intrinsics:
            logger.warning(
                "the calibration %s was made with intrinsics %s, the config now has %s: recalibrate if the "
                "camera or its resolution changed",
                self.calibration_fpath,
                stored,
                self.intrinsics,
            )
        self.mapper = PlaneMapper(
            self.camera_calibration.T_base_cam_array, self.intrinsics, self.crop, self.config.plane_x_m
        )

    # --- features ---------------------------------------------------------------------------------------------
    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        return dough_observation_features(self.config.camera_key)

    @cached_property
    def action_features(self) -> dict[str, type]:
        return dough_action_features()

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return self.mapper is not None

    # --- connection -------------------------------------------------------------------------------------------
    def connect(self, calibrate: bool = True) -> None:
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        self._signals.enable()  # before anything moves (the calibration moves too)
        try:
            self.arm.connect()
            self.gripper.connect()
            self.gripper.activate(GripperMode.PINCH, timeout_s=self.config.gripper_activation_timeout_s)
            for cam in self.cameras.values():
                cam.connect()
            self._connected = True
            self._estopped = False
            if not self.is_calibrated:
                if calibrate:
                    self.calibrate()
                else:
                    logger.warning(
                        "%s has no camera calibration: motion stays blocked until calibrate()", self
                    )
            self.configure()
        except BaseException:
            self._connected = True  # let disconnect() close whatever did open
            self.disconnect()
            raise
        logger.info("%s connected", self)

    def configure(self) -> None:
        """Nothing to configure beyond connect(): speeds and limits are applied per command."""

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            with deferred_signals():
                errors: list[str] = []
                if self.arm.connected:
                    try:
                        self.arm.stop()
                    except Exception as exc:  # keep closing the rest
                        errors.append(f"stopL: {exc}")
                if self.gripper.is_connected:
                    try:
                        self.gripper.stop()
                    except Exception as exc:
                        errors.append(f"gripper stop: {exc}")
                for what, fn in (("gripper", self.gripper.disconnect), ("arm", self.arm.disconnect)):
                    try:
                        fn()
                    except Exception as exc:
                        errors.append(f"{what}: {exc}")
                for key, cam in self.cameras.items():
                    try:
                        if cam.is_connected:
                            cam.disconnect()
                    except Exception as exc:
                        errors.append(f"camera {key}: {exc}")
                self._connected = False
                if errors:
                    logger.warning("%s disconnected with errors: %s", self, "; ".join(errors))
                else:
                    logger.info("%s disconnected", self)
        finally:
            self._signals.restore()

    # --- calibration procedure --------------------------------------------------------------------------------
    def calibration_poses(self) -> list[list[float]]:
        """TCP poses on the working plane: a grid over the metric workspace, each with small tool turns."""
        cfg = self.config
        (y0, y1), (z0, z1), m = cfg.workspace_y_m, cfg.workspace_z_m, cfg.calibration_margin
        cols, rows = cfg.calibration_grid
        ys = np.linspace(y0 + m * (y1 - y0), y1 - m * (y1 - y0), cols)
        zs = np.linspace(z0 + m * (z1 - z0), z1 - m * (z1 - z0), rows)
        poses = []
        for z in zs:
            for y in ys:
                for turn in cfg.calibration_turns_deg:
                    R = self.tool_down @ rot_z(turn)
                    poses.append(transform_to_pose(make_transform(R, [cfg.plane_x_m, y, z])))
        return poses

    def calibrate(self) -> None:
        """Run the AprilTag calibration (the arm visits ``calibration_poses()``), save and load the result."""
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} must be connected to calibrate")
        self._check_estop()
        cfg = self.config
        cam = self.cameras[cfg.camera_key]
        views = collect_views(
            self.calibration_poses(),
            move_to=self.arm.move_l,
            read_tcp=lambda: pose_to_transform(self.arm.tcp_pose()),
            capture=lambda: cam.async_read(timeout_ms=cfg.camera_timeout_ms),
            detector=TagDetector(cfg.tag_id),
            intrinsics=self.intrinsics,
            tag_size=cfg.tag_size_m,
        )
        result = solve_base_camera(
            views,
            self.T_ee_tag,
            self.intrinsics,
            cfg.tag_size_m,
            cfg.tag_id,
            min_views=cfg.min_calibration_views,
            refine=cfg.calibration_refine,
        )
        logger.info(
            "calibration: %d views, residual %.2f mm / %.3f deg, reprojection %.3f px",
            result.num_views,
            result.residual_position_mm,
            result.residual_rotation_deg,
            result.reprojection_rms_px,
        )
        if result.residual_position_mm > cfg.max_calibration_residual_mm:
            raise CalibrationError(
                f"calibration residual {result.residual_position_mm:.1f} mm exceeds "
                f"max_calibration_residual_mm={cfg.max_calibration_residual_mm}: check tag_offset_m/tag_rotvec, "
                "the intrinsics and that the tag is flat"
            )
        self.camera_calibration = result
        self._save_calibration()
        self._build_mapper()
        logger.info("calibration saved to %s", self.calibration_fpath)

    # --- safety -----------------------------------------------------------------------------------------------
    def _check_estop(self) -> None:
        if self._estopped:
            raise EmergencyStopActiveError(
                "software emergency stop is active; call reset_emergency_stop() first"
            )

    def emergency_stop(self) -> list[str]:
        """Stop the arm (stopL) and the fingers now, then block motion until ``reset_emergency_stop()``.

        Tries both even if one fails; returns the errors (also logged) instead of raising.
        """
        self._estopped = True
        errors = []
        for what, fn in (("arm", self.arm.stop), ("gripper", self.gripper.stop)):
            try:
                fn()
            except Exception as exc:
                errors.append(f"{what}: {exc}")
        logger.error("EMERGENCY STOP%s", f" (errors: {'; '.join(errors)})" if errors else "")
        return errors

    def reset_emergency_stop(self) -> None:
        self.arm.check_safety()
        self._estopped = False

    # --- command mapping --------------------------------------------------------------------------------------
    def plan_command(self, action: RobotAction | np.ndarray) -> CommandReport:
        """Validate, clamp and map an action to a TCP pose and finger position (nothing is sent)."""
        if self.mapper is None:
            raise NotCalibratedError(
                f"{self} has no camera calibration ({self.calibration_fpath}); run `lerobot-dough calibrate "
                "--robot.type=ur5_robotiq ...` first"
            )
        cfg = self.config
        requested = vector_from_robot_dict(action) if isinstance(action, Mapping) else as_action(action)
        sent = requested.copy()
        reasons: list[str] = []
        for i, (name, (lo, hi)) in enumerate(
            (("x", cfg.workspace_x), ("y", cfg.workspace_y), ("d", (0.0, 1.0)))
        ):
            idx = 3 if name == "d" else i
            v = float(np.clip(sent[idx], lo, hi))
            if v != sent[idx]:
                reasons.append(f"{name}={sent[idx]:.4f} clamped to [{lo}, {hi}]")
                sent[idx] = v
        point = self.mapper.image_to_base(sent[:2])
        for axis, name, (lo, hi) in ((1, "base y", cfg.workspace_y_m), (2, "base z", cfg.workspace_z_m)):
            v = float(np.clip(point[axis], lo, hi))
            if v != point[axis]:
                reasons.append(f"{name}={point[axis]:.4f} m clamped to [{lo}, {hi}] m")
                point[axis] = v
        point[0] = cfg.plane_x_m
        if any(r.startswith("base") for r in reasons):
            sent[:2] = self.mapper.base_to_image(point)
        R = tool_rotation(self.tool_down, int(sent[GAMMA_INDEX]))
        pose = transform_to_pose(make_transform(R, point))
        grip = round(
            cfg.gripper_open_position
            + (1.0 - sent[3]) * (cfg.gripper_closed_position - cfg.gripper_open_position)
        )
        return CommandReport(requested, sent, pose, int(grip), bool(reasons), reasons)

    # --- LeRobot Robot API ------------------------------------------------------------------------------------
    def send_action(self, action: RobotAction) -> RobotAction:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected; run connect() first")
        self._check_estop()
        report = self.plan_command(action)
        if report.clamped:
            logger.warning("action clamped: %s", "; ".join(report.reasons))
        self.last_command = report
        cfg = self.config
        try:
            self.gripper.move(report.gripper_position, cfg.gripper_speed, cfg.gripper_force, wait=False)
            self.arm.move_l(report.pose)  # stops the arm itself when interrupted
            self.gripper.wait_until_stopped(report.gripper_position, timeout_s=cfg.gripper_motion_timeout_s)
        except (KeyboardInterrupt, SystemExit):  # Ctrl-C, SIGTERM/SIGHUP: the fingers stop too
            with deferred_signals():
                try:
                    self.gripper.stop()
                except Exception as exc:
                    logger.error("could not stop the gripper: %s", exc)
            raise
        return robot_action_dict(report.sent)

    def _camera_image(self) -> np.ndarray:
        cam = self.cameras[self.config.camera_key]
        frame = cam.async_read(timeout_ms=self.config.camera_timeout_ms)
        if frame.shape[:2] != (self.intrinsics.height, self.intrinsics.width):
            raise RobotSafetyError(
                f"camera frame is {frame.shape[1]}x{frame.shape[0]}, but the intrinsics are for "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )
        h, w = DISPLAY_IMAGE_HW
        return cv2.resize(self.crop.apply(frame), (w, h), interpolation=cv2.INTER_AREA)

    def measured_state(self) -> np.ndarray:
        """The absolute state ``<x, y, gamma, d>`` from the actual TCP pose and the finger position."""
        pose = self.arm.tcp_pose()
        T = pose_to_transform(pose)
        if self.mapper is not None:
            xy = self.mapper.base_to_image(T[:3, 3])
        else:
            xy = np.array([np.nan, np.nan])
        gamma, _ = nearest_gamma(T[:3, :3], self.tool_down)
        status = self.gripper.read_status()
        cfg = self.config
        d = (cfg.gripper_closed_position - status.position) / (
            cfg.gripper_closed_position - cfg.gripper_open_position
        )
        return np.array([xy[0], xy[1], gamma, float(np.clip(d, 0.0, 1.0))], dtype=np.float64)

    def get_observation(self) -> RobotObservation:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected; run connect() first")
        obs: dict[str, Any] = robot_action_dict(self.measured_state())
        obs[self.config.camera_key] = self._camera_image()
        publish(self, obs)  # the game teleoperator shows it (lerobot-record / lerobot-teleoperate)
        return obs
