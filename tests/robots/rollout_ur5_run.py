"""Run LeRobot's stock ``lerobot-rollout`` on ``--robot.type=ur5_robotiq`` wired to what a test can run.

Usage: python rollout_ur5_run.py <lerobot-rollout arguments...>. The robot is built from the parsed
``--robot.*`` config as LeRobot builds it, except for the parts that cannot run here: the arm talks to the fake
UR controller, the camera renders the fingertip tag where the fake arm is, and the ground-truth calibration is
stored. The gripper is the real Modbus TCP driver against a Robotiq test server this script starts (its port is
appended as ``--robot.gripper_port``). Prints ``MOVES <n>`` (the arm's ``moveL`` calls) at the end.
"""

from __future__ import annotations

import math
import sys

import lerobot.rollout.context as rollout_context
import numpy as np
from robot_cell import TagCamera
from robotiq_device import RobotiqServer
from test_ur5_robotiq import _true_calibration

from lerobot_dough.robots.ur5_robotiq import FakeURController, UR5Robotiq, UR5RobotiqConfig

ARM = FakeURController(initial_pose=[0.45, 0.0, 0.30, math.pi, 0.0, 0.0], time_scale=20.0)


def make_robot(config: UR5RobotiqConfig) -> UR5Robotiq:
    camera = TagCamera(config.cameras[config.camera_key], ARM, np.eye(4), config.tag_size_m, config.tag_id)
    robot = UR5Robotiq(config, arm_backend=ARM, cameras={config.camera_key: camera})
    _true_calibration(robot)
    return robot


if __name__ == "__main__":
    from lerobot.scripts.lerobot_rollout import main

    server = RobotiqServer().start()
    rollout_context.make_robot_from_config = make_robot
    sys.argv = ["lerobot-rollout", *sys.argv[1:], f"--robot.gripper_port={server.port}"]
    try:
        main()
    finally:
        print("MOVES", sum(1 for name, _ in ARM.calls if name == "moveL"), flush=True)
        server.stop()
