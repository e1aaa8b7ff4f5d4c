"""Dough robots as LeRobot robots: the real UR5 + Robotiq 3-Finger cell and the simulated cell.

Importing this package registers ``--robot.type=ur5_robotiq`` and ``--robot.type=dough_sim`` (the plug-in
``lerobot_robot_dough`` imports it). Both share the features of ``lerobot_dough.robots.features``.
"""

from lerobot_dough.robots.dough_sim import DoughSim, DoughSimConfig
from lerobot_dough.robots.features import CAMERA_KEY, dough_action_features, dough_observation_features
from lerobot_dough.robots.ur5_robotiq import UR5Robotiq, UR5RobotiqConfig

__all__ = [
    "CAMERA_KEY",
    "DoughSim",
    "DoughSimConfig",
    "UR5Robotiq",
    "UR5RobotiqConfig",
    "dough_action_features",
    "dough_observation_features",
]
