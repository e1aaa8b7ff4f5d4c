"""``FakeURController``: a stand-in for a UR controller reached through ur-rtde, for tests and dry runs.

Faithful to what we rely on: poses are ``[x, y, z, rx, ry, rz]`` in metres and rotation vectors, ``moveL`` moves
the TCP along a straight line at the commanded speed (time can be scaled up), calls made while disconnected raise
``RuntimeError`` (as ur-rtde's interfaces do), out-of-range speed/acceleration raise ``ValueError`` (ur-rtde's
range checks), ``moveL`` returns ``False`` in a protective stop or for an unreachable pose, and a protective stop
freezes the arm and shows in ``isProtectiveStopped()`` / ``getSafetyMode() == 3``. Test hooks: ``refuse_connection``,
``trigger_protective_stop()``, ``protective_stop_during_next_move(fraction)``, ``hang_next_call_s`` and ``calls``.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from lerobot_dough.robots.geometry import make_transform, matrix_to_rotvec, rotvec_to_matrix
from lerobot_dough.robots.ur5_robotiq.limits import (
    TOOL_ACCELERATION_MAX,
    TOOL_SPEED_MAX,
    UR5_INNER_RADIUS_M,
    UR5_REACH_M,
)


class FakeURController:
    """Implements ``ArmBackend`` with a kinematic TCP model."""

    def __init__(
        self,
        initial_pose: list[float] | None = None,
        time_scale: float = 1.0,
        reach_m: float = UR5_REACH_M,
    ) -> None:
        self.time_scale = float(time_scale)
        self.reach_m = reach_m
        self._pose = np.asarray(initial_pose or [0.45, 0.0, 0.35, math.pi, 0.0, 0.0], dtype=np.float64)
        self._motion: tuple[np.ndarray, np.ndarray, float, float] | None = None  # start, target, t0, duration
        self._stop_at_fraction: float | None = None
        self._connected = False
        self._protective = False
        self._estop = False
        self._lock = threading.RLock()
        self.refuse_connection = False
        self.hang_next_call_s = 0.0
        self.calls: list[tuple[str, tuple]] = []

    # --- helpers ----------------------------------------------------------------------------------------------
    def _enter(self, name: str, *args: Any) -> None:
        self.calls.append((name, args))
        if self.hang_next_call_s:
            hang, self.hang_next_call_s = self.hang_next_call_s, 0.0
            time.sleep(hang)  # a controller that stopped answering
        if name != "connect" and not self._connected:
            raise RuntimeError(f"{name}: RTDE interface is not connected to the robot")

    def _advance(self) -> None:
        if self._motion is None:
            return
        start, target, t0, duration = self._motion
        frac = 1.0 if duration <= 0 else min(1.0, (time.monotonic() - t0) * self.time_scale / duration)
        if self._stop_at_fraction is not None and frac >= self._stop_at_fraction:
            frac = self._stop_at_fraction
            self._protective = True
            self._stop_at_fraction = None
            self._motion = None
        self._pose = self._interpolate(start, target, frac)
        if frac >= 1.0:
            self._motion = None

    @staticmethod
    def _interpolate(a: np.ndarray, b: np.ndarray, frac: float) -> np.ndarray:
        Ra, Rb = rotvec_to_matrix(a[3:]), rotvec_to_matrix(b[3:])
        R = Ra @ rotvec_to_matrix(matrix_to_rotvec(Ra.T @ Rb) * frac)
        T = make_transform(R, a[:3] + (b[:3] - a[:3]) * frac)
        return np.concatenate([T[:3, 3], matrix_to_rotvec(T[:3, :3])])

    # --- ArmBackend -------------------------------------------------------------------------------------------
    def connect(self) -> None:
        self._enter("connect")
        if self.refuse_connection:
            raise RuntimeError(
                "One of the RTDE input registers are already in use! / connect: Connection refused"
            )
        self._connected = True

    def disconnect(self) -> None:
        self.calls.append(("disconnect", ()))
        with self._lock:
            self._advance()
            self._motion = None
            self._connected = False

    def isConnected(self) -> bool:
        return self._connected

    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool:
        self._enter("isPoseWithinSafetyLimits", list(pose))
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (6,) or not np.all(np.isfinite(p)):
            return False
        r = float(np.linalg.norm(p[:3]))
        return UR5_INNER_RADIUS_M <= r <= self.reach_m

    def moveL(
        self, pose: list[float], speed: float = 0.25, acceleration: float = 1.2, asynchronous: bool = False
    ) -> bool:
        self._enter("moveL", list(pose), speed, acceleration, asynchronous)
        if not 0.0 <= speed <= TOOL_SPEED_MAX:
            raise ValueError(f"speed {speed} is outside the range [0, {TOOL_SPEED_MAX}]")
        if not 0.0 <= acceleration <= TOOL_ACCELERATION_MAX:
            raise ValueError(f"acceleration {acceleration} is outside the range [0, {TOOL_ACCELERATION_MAX}]")
        with self._lock:
            self._advance()
            if self._protective or self._estop:
                return False
            target = np.asarray(pose, dtype=np.float64)
            if target.shape != (6,) or not np.all(np.isfinite(target)):
                return False
            r = float(np.linalg.norm(target[:3]))
            if not UR5_INNER_RADIUS_M <= r <= self.reach_m:
                return False
            distance = float(np.linalg.norm(target[:3] - self._pose[:3]))
            duration = distance / max(speed, 1e-9) + speed / max(acceleration, 1e-9)
            self._motion = (self._pose.copy(), target, time.monotonic(), duration)
        if not asynchronous:
            while True:
                with self._lock:
                    self._advance()
                    if self._motion is None:
                        return not self._protective
                time.sleep(0.001)
        return True

    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None:
        self._enter("stopL", a, asynchronous)
        with self._lock:
            self._advance()
            self._motion = None

    def isSteady(self) -> bool:
        self._enter("isSteady")
        with self._lock:
            self._advance()
            return self._motion is None

    def getActualTCPPose(self) -> list[float]:
        self._enter("getActualTCPPose")
        with self._lock:
            self._advance()
            return [float(v) for v in self._pose]

    def isProtectiveStopped(self) -> bool:
        self._enter("isProtectiveStopped")
        with self._lock:
            self._advance()
            return self._protective

    def isEmergencyStopped(self) -> bool:
        self._enter("isEmergencyStopped")
        return self._estop

    def getSafetyMode(self) -> int:
        self._enter("getSafetyMode")
        with self._lock:
            self._advance()
            return 7 if self._estop else 3 if self._protective else 1

    # --- test hooks -------------------------------------------------------------------------------------------
    def trigger_protective_stop(self) -> None:
        with self._lock:
            self._advance()
            self._motion = None
            self._protective = True

    def protective_stop_during_next_move(self, fraction: float = 0.5) -> None:
        self._stop_at_fraction = float(fraction)

    def clear_protective_stop(self) -> None:
        self._protective = False

    def moving(self) -> bool:
        with self._lock:
            self._advance()
            return self._motion is not None
