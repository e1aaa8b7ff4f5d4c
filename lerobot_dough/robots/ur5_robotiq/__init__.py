"""The real dough cell: UR5 (ur-rtde) + Robotiq 3-Finger (Modbus TCP) + camera (``--robot.type=ur5_robotiq``)."""

from lerobot_dough.robots.ur5_robotiq.arm import ArmBackend, RTDEArmBackend, URArm
from lerobot_dough.robots.ur5_robotiq.config_ur5_robotiq import UR5RobotiqConfig
from lerobot_dough.robots.ur5_robotiq.fake import FakeURController
from lerobot_dough.robots.ur5_robotiq.robotiq_modbus import GripperMode, GripperStatus, Robotiq3FGripper
from lerobot_dough.robots.ur5_robotiq.ur5_robotiq import CommandReport, UR5Robotiq

__all__ = [
    "ArmBackend",
    "CommandReport",
    "FakeURController",
    "GripperMode",
    "GripperStatus",
    "RTDEArmBackend",
    "Robotiq3FGripper",
    "UR5Robotiq",
    "UR5RobotiqConfig",
    "URArm",
]
