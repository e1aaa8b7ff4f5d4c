"""The UR5 arm behind a small backend interface, with timeouts and safety checks on every call.

``ArmBackend`` is the subset of ur-rtde's ``RTDEControlInterface`` + ``RTDEReceiveInterface`` that we call (same
method names, units: metres, rotation vectors, m/s, m/s^2). ``RTDEArmBackend`` is the real one;
``lerobot_dough.robots.ur5_robotiq.fake.FakeURController`` a faithful stand-in for tests. ``URArm`` adds what
ur-rtde does not: a wall-clock timeout on every call (a dead controller never hangs the caller), protective-stop
detection before and during motion, speed/acceleration limits and a stop when Ctrl-C, SIGTERM or SIGHUP
(``signals.Terminated``) interrupts a move. The calls run on a daemon thread, so a hung ur-rtde call cannot keep
the process from exiting.
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from lerobot_dough.robots.errors import CommandTimeoutError, ProtectiveStopError, RobotSafetyError
from lerobot_dough.robots.geometry import pose_to_transform, rotation_angle_deg
from lerobot_dough.robots.ur5_robotiq.signals import deferred_signals

logger = logging.getLogger(__name__)
T = TypeVar("T")

#: UR safety modes (``RTDEReceiveInterface.getSafetyMode()``).
SAFETY_MODES: dict[int, str] = {
    1: "normal",
    2: "reduced",
    3: "protective stop",
    4: "recovery",
    5: "safeguard stop",
    6: "system emergency stop",
    7: "robot emergency stop",
    8: "violation",
    9: "fault",
    10: "validate joint id",
    11: "undefined safety mode",
    12: "automatic mode safeguard stop",
    13: "system three-position enabling stop",
}
SAFE_MODES = frozenset({1, 2})


@runtime_checkable
class ArmBackend(Protocol):
    """The ur-rtde calls we make (names as in ur-rtde, so the real interfaces satisfy it by delegation)."""

    def connect(self) -> None: ...
    def disconnect(self) -> None: ...
    def isConnected(self) -> bool: ...
    def moveL(
        self, pose: list[float], speed: float, acceleration: float, asynchronous: bool = False
    ) -> bool: ...
    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None: ...
    def isSteady(self) -> bool: ...
    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool: ...
    def getActualTCPPose(self) -> list[float]: ...
    def isProtectiveStopped(self) -> bool: ...
    def isEmergencyStopped(self) -> bool: ...
    def getSafetyMode(self) -> int: ...


class RTDEArmBackend:
    """The real controller: ``rtde_control.RTDEControlInterface`` + ``rtde_receive.RTDEReceiveInterface``."""

    def __init__(self, host: str, frequency: float = -1.0) -> None:
        self.host = host
        self.frequency = frequency
        self._control: Any = None
        self._receive: Any = None

    def connect(self) -> None:
        import rtde_control
        import rtde_receive

        # Both constructors raise RuntimeError at once when no controller listens at host.
        self._receive = rtde_receive.RTDEReceiveInterface(self.host, self.frequency)
        self._control = rtde_control.RTDEControlInterface(self.host, self.frequency)

    def disconnect(self) -> None:
        for iface in (self._control, self._receive):
            if iface is not None:
                iface.disconnect()
        self._control = self._receive = None

    def _c(self) -> Any:
        if self._control is None:
            raise RuntimeError("RTDE control interface is not connected")
        return self._control

    def _r(self) -> Any:
        if self._receive is None:
            raise RuntimeError("RTDE receive interface is not connected")
        return self._receive

    def isConnected(self) -> bool:
        return bool(
            self._control and self._receive and self._control.isConnected() and self._receive.isConnected()
        )

    def moveL(self, pose: list[float], speed: float, acceleration: float, asynchronous: bool = False) -> bool:
        return bool(self._c().moveL(list(pose), speed, acceleration, asynchronous))

    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None:
        self._c().stopL(a, asynchronous)

    def isSteady(self) -> bool:
        return bool(self._c().isSteady())

    def isPoseWithinSafetyLimits(self, pose: list[float]) -> bool:
        return bool(self._c().isPoseWithinSafetyLimits(list(pose)))

    def getActualTCPPose(self) -> list[float]:
        return list(self._r().getActualTCPPose())

    def isProtectiveStopped(self) -> bool:
        return bool(self._r().isProtectiveStopped())

    def isEmergencyStopped(self) -> bool:
        return bool(self._r().isEmergencyStopped())

    def getSafetyMode(self) -> int:
        return int(self._r().getSafetyMode())


class _DaemonWorker:
    """One daemon thread that runs the submitted calls in order.

    Not a ``ThreadPoolExecutor``: Python joins its (non-daemon) threads at exit, so one ur-rtde call that never
    returns would keep a stopped process alive.
    """

    def __init__(self, name: str) -> None:
        self._queue: queue.SimpleQueue[
            tuple[concurrent.futures.Future[Any], Callable[..., Any], tuple] | None
        ]
        self._queue = queue.SimpleQueue()
        threading.Thread(target=self._run, name=name, daemon=True).start()

    def submit(self, fn: Callable[..., T], *args: Any) -> concurrent.futures.Future[T]:
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        self._queue.put((future, fn, args))
        return future

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            future, fn, args = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(*args))
            except BaseException as exc:
                future.set_exception(exc)

    def shutdown(self) -> None:
        """Cancel what has not started and let the thread end after the call it runs (if that ever returns)."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not None:
                item[0].cancel()
        self._queue.put(None)


class URArm:
    """Safe, time-bounded access to an ``ArmBackend``.

    All backend calls run on one worker thread (ur-rtde objects are not thread-safe, and one thread serialises
    them) and are awaited with a timeout; after a timeout the arm is marked unusable because the stuck call may
    still be running.
    """

    def __init__(
        self,
        backend: ArmBackend,
        *,
        speed: float,
        acceleration: float,
        stop_deceleration: float,
        call_timeout_s: float,
        connect_timeout_s: float,
        motion_timeout_margin_s: float,
        position_tolerance_m: float = 0.002,
        rotation_tolerance_deg: float = 1.0,
        poll_interval_s: float = 0.01,
    ) -> None:
        self.backend = backend
        self.speed, self.acceleration, self.stop_deceleration = speed, acceleration, stop_deceleration
        self.call_timeout_s, self.connect_timeout_s = call_timeout_s, connect_timeout_s
        self.motion_timeout_margin_s = motion_timeout_margin_s
        self.position_tolerance_m, self.rotation_tolerance_deg = position_tolerance_m, rotation_tolerance_deg
        self.poll_interval_s = poll_interval_s
        self._executor: _DaemonWorker | None = None
        self._broken: str | None = None
        self.connected = False

    # --- time-bounded calls -----------------------------------------------------------------------------------
    def _call(self, what: str, fn: Callable[..., T], *args: Any, timeout: float | None = None) -> T:
        if self._broken:
            raise CommandTimeoutError(
                f"arm controller unusable after an earlier timeout ({self._broken}); reconnect"
            )
        if self._executor is None:
            self._executor = _DaemonWorker("ur-rtde")
        future = self._executor.submit(fn, *args)
        limit = self.call_timeout_s if timeout is None else timeout
        try:
            return future.result(timeout=limit)
        except concurrent.futures.TimeoutError as exc:
            self._broken = what
            raise CommandTimeoutError(f"UR controller did not answer '{what}' within {limit} s") from exc

    # --- connection -------------------------------------------------------------------------------------------
    def connect(self) -> None:
        self._broken = None
        self._call("connect", self.backend.connect, timeout=self.connect_timeout_s)
        self.connected = True
        self.check_safety()

    def disconnect(self) -> None:
        try:
            if self.connected and not self._broken:
                self._call("disconnect", self.backend.disconnect)
        finally:
            self.connected = False
            if self._executor is not None:
                self._executor.shutdown()
                self._executor = None

    # --- state ------------------------------------------------------------------------------------------------
    def check_safety(self) -> None:
        """Raise ``ProtectiveStopError`` unless the controller is in normal or reduced safety mode."""
        if self._call("isEmergencyStopped", self.backend.isEmergencyStopped):
            raise ProtectiveStopError(
                "the UR controller is emergency-stopped; release the e-stop and restart"
            )
        if self._call("isProtectiveStopped", self.backend.isProtectiveStopped):
            raise ProtectiveStopError(
                "the UR controller is in a protective stop (collision or limit); clear it on the teach pendant "
                "(or the dashboard's unlockProtectiveStop) and retry"
            )
        mode = self._call("getSafetyMode", self.backend.getSafetyMode)
        if mode not in SAFE_MODES:
            raise ProtectiveStopError(
                f"the UR controller is in safety mode {mode} ({SAFETY_MODES.get(mode, '?')})"
            )

    def tcp_pose(self) -> list[float]:
        pose = self._call("getActualTCPPose", self.backend.getActualTCPPose)
        if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
            raise RobotSafetyError(f"controller returned an invalid TCP pose {pose}")
        return list(pose)

    # --- motion -----------------------------------------------------------------------------------------------
    def stop(self) -> None:
        self._call("stopL", self.backend.stopL, self.stop_deceleration, False)

    def move_l(self, pose: list[float]) -> list[float]:
        """Linear move to ``pose`` (blocking, bounded); returns the actual TCP pose reached.

        Raises ``ProtectiveStopError`` if the controller stops protectively before or during the motion,
        ``RobotSafetyError`` if the pose is outside the controller's safety limits, ``CommandTimeoutError`` if
        the motion does not finish in time (the arm is stopped first).
        """
        if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f"pose must be 6 finite numbers [x, y, z, rx, ry, rz], got {pose}")
        self.check_safety()
        if not self._call("isPoseWithinSafetyLimits", self.backend.isPoseWithinSafetyLimits, pose):
            raise RobotSafetyError(
                f"pose {np.round(pose, 4).tolist()} is outside the controller's safety limits"
            )
        start = self.tcp_pose()
        distance = float(np.linalg.norm(np.subtract(pose[:3], start[:3])))
        budget = distance / self.speed + 2 * self.speed / self.acceleration + self.motion_timeout_margin_s
        try:  # from the moveL on: an interrupt while it is being accepted stops the arm too
            accepted = self._call("moveL", self.backend.moveL, pose, self.speed, self.acceleration, True)
            if not accepted:
                self.check_safety()
                raise RobotSafetyError(f"the UR controller rejected moveL to {np.round(pose, 4).tolist()}")
            deadline = time.monotonic() + budget
            target = pose_to_transform(pose)
            while True:
                if self._call("isProtectiveStopped", self.backend.isProtectiveStopped):
                    raise ProtectiveStopError(
                        "protective stop during the motion (collision?); clear it on the teach pendant and retry"
                    )
                actual = self.tcp_pose()
                T = pose_to_transform(actual)
                close = (
                    np.linalg.norm(T[:3, 3] - target[:3, 3]) <= self.position_tolerance_m
                    and rotation_angle_deg(T[:3, :3], target[:3, :3]) <= self.rotation_tolerance_deg
                )
                if close and self._call("isSteady", self.backend.isSteady):
                    return actual
                if time.monotonic() > deadline:
                    self.stop()
                    raise CommandTimeoutError(
                        f"moveL did not reach its target within {budget:.1f} s; arm stopped"
                    )
                time.sleep(self.poll_interval_s)
        except (KeyboardInterrupt, SystemExit) as exc:  # Ctrl-C, SIGTERM/SIGHUP, sys.exit from a handler
            logger.warning("interrupted during a motion (%s): stopping the arm", type(exc).__name__)
            with deferred_signals():  # a second signal must not cut the stop short
                try:
                    self.stop()
                except Exception as stop_error:  # the interrupt is what the caller must see
                    logger.error("could not stop the arm: %s", stop_error)
            raise
