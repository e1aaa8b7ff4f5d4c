"""Fixtures for the robot tests: a real Modbus TCP gripper device, the fake UR controller and a tag camera."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from robot_cell import TagCamera, make_ur5_config
from robotiq_device import RobotiqServer

from lerobot_dough.robots.geometry import make_transform, rotvec_to_matrix
from lerobot_dough.robots.ur5_robotiq import FakeURController, Robotiq3FGripper, UR5Robotiq


@pytest.fixture
def robotiq_server() -> Iterator[RobotiqServer]:
    server = RobotiqServer(unit_id=0).start()
    yield server
    server.stop()


@pytest.fixture
def ur5_parts(robotiq_server: RobotiqServer, tmp_path: Path) -> dict[str, Any]:
    """A UR5Robotiq wired to the fake controller (time x20), the Modbus test gripper and the tag camera."""
    cfg = make_ur5_config(robotiq_server.port, tmp_path / "calibration")
    arm = FakeURController(initial_pose=[0.45, 0.0, 0.30, math.pi, 0.0, 0.0], time_scale=20.0)
    T_ee_tag = make_transform(rotvec_to_matrix(cfg.tag_rotvec), cfg.tag_offset_m)
    cam = TagCamera(cfg.cameras[cfg.camera_key], arm, T_ee_tag, cfg.tag_size_m, cfg.tag_id)
    gripper = Robotiq3FGripper("127.0.0.1", robotiq_server.port, timeout_s=0.5)
    robot = UR5Robotiq(cfg, arm_backend=arm, gripper=gripper, cameras={cfg.camera_key: cam})
    return {"robot": robot, "arm": arm, "camera": cam, "server": robotiq_server, "config": cfg}
