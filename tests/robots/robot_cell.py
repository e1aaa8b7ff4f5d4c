"""The synthetic test cell: true camera pose and intrinsics, a tag-rendering camera and a UR5 config factory."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from lerobot.cameras import Camera
from lerobot.cameras.opencv import OpenCVCameraConfig

from lerobot_dough.robots.calibration import render_tag_image
from lerobot_dough.robots.geometry import (
    CameraIntrinsics,
    invert_transform,
    make_transform,
    pose_to_transform,
    rotvec_to_matrix,
)
from lerobot_dough.robots.ur5_robotiq import FakeURController, UR5RobotiqConfig

#: Ground-truth camera pose of the synthetic cell: 0.55 m in front of the working plane (x = 0.45), looking
#: along +x, image x = -base y, image y = -base z, slightly tilted so nothing is axis-aligned.
CAMERA_R = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_BASE_CAM_TRUE = make_transform(CAMERA_R @ rotvec_to_matrix([0.03, -0.04, 0.02]), [-0.10, 0.01, 0.27])
INTRINSICS = CameraIntrinsics(fx=910.0, fy=905.0, cx=641.0, cy=357.0, width=1280, height=720)


class TagCamera(Camera):
    """A LeRobot camera that renders the fingertip AprilTag where the fake arm's TCP currently is."""

    def __init__(
        self,
        config: OpenCVCameraConfig,
        arm: FakeURController,
        T_ee_tag: np.ndarray,
        tag_size: float,
        tag_id: int,
    ):
        super().__init__(config)
        self.arm, self.T_ee_tag, self.tag_size, self.tag_id = arm, T_ee_tag, tag_size, tag_id
        self._connected = False
        self.frames = 0

    @property
    def is_connected(self) -> bool:
        return self._connected

    @staticmethod
    def find_cameras() -> list[dict[str, Any]]:
        return []

    def connect(self, warmup: bool = True) -> None:
        self._connected = True

    def read(self) -> np.ndarray:
        if not self._connected:
            raise RuntimeError("camera not connected")
        pose = self.arm.getActualTCPPose()
        T_cam_tag = invert_transform(T_BASE_CAM_TRUE) @ pose_to_transform(pose) @ self.T_ee_tag
        self.frames += 1
        return render_tag_image(T_cam_tag, INTRINSICS, self.tag_size, self.tag_id)

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read()

    def disconnect(self) -> None:
        self._connected = False


def make_ur5_config(gripper_port: int, calibration_dir: Path, **overrides: Any) -> UR5RobotiqConfig:
    """A config for the test cell. LeRobot reads HF_LEROBOT_CALIBRATION at import time, so every test passes its
    own ``calibration_dir`` (never the user's calibration folder)."""
    kw: dict[str, Any] = dict(
        calibration_dir=calibration_dir,
        robot_ip="127.0.0.1",
        gripper_host="127.0.0.1",
        gripper_port=gripper_port,
        gripper_timeout_s=0.5,
        camera_fx=INTRINSICS.fx,
        camera_fy=INTRINSICS.fy,
        camera_cx=INTRINSICS.cx,
        camera_cy=INTRINSICS.cy,
        tag_size_m=0.06,
        tag_id=5,
        calibration_grid=[2, 2],
        call_timeout_s=0.5,
        motion_timeout_margin_s=2.0,
        speed_m_s=0.25,
        acceleration_m_s2=1.2,
    )
    kw.update(overrides)
    return UR5RobotiqConfig(**kw)
