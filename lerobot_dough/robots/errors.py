"""Errors raised by the robots: each names what went wrong and, where possible, what to do about it."""

from __future__ import annotations


class RobotSafetyError(RuntimeError):
    """A safety condition stops the robot from executing a command."""


class ProtectiveStopError(RobotSafetyError):
    """The UR controller is in a protective stop (or another non-normal safety mode)."""


class EmergencyStopActiveError(RobotSafetyError):
    """The software emergency stop was triggered; motion stays blocked until it is reset."""


class CommandTimeoutError(TimeoutError):
    """A call to the arm controller, the gripper or a camera did not finish within its timeout."""


class NotCalibratedError(RuntimeError):
    """The camera-to-base calibration is missing, so image coordinates cannot be mapped to poses."""


class CalibrationError(RuntimeError):
    """The AprilTag calibration could not be computed (tag not found, too few views, bad residual)."""


class GripperError(RuntimeError):
    """The Robotiq gripper could not be reached or did not accept a command."""


class GripperTimeoutError(GripperError, CommandTimeoutError):
    """The gripper did not answer (or did not finish a motion) within the timeout."""


class GripperFaultError(GripperError):
    """The gripper reports a fault code (gFLT)."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code
