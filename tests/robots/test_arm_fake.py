"""URArm (timeouts, protective stops, limits) against the fake UR controller."""

from __future__ import annotations

import math
import time

import pytest

from lerobot_dough.robots.errors import CommandTimeoutError, ProtectiveStopError, RobotSafetyError
from lerobot_dough.robots.ur5_robotiq import ArmBackend, FakeURController, RTDEArmBackend, URArm

START = [0.45, 0.0, 0.30, math.pi, 0.0, 0.0]


def make_arm(fake: FakeURController, **kw) -> URArm:
    args = dict(
        speed=0.25,
        acceleration=1.2,
        stop_deceleration=2.0,
        call_timeout_s=0.5,
        connect_timeout_s=1.0,
        motion_timeout_margin_s=1.0,
    )
    args.update(kw)
    return URArm(fake, **args)


def test_backends_satisfy_the_protocol() -> None:
    assert isinstance(FakeURController(), ArmBackend)
    assert isinstance(RTDEArmBackend("127.0.0.1"), ArmBackend)


def test_fake_is_faithful_to_units_and_errors() -> None:
    fake = FakeURController(initial_pose=START, time_scale=50.0)
    with pytest.raises(RuntimeError, match="not connected"):
        fake.getActualTCPPose()
    fake.connect()
    with pytest.raises(ValueError, match="speed"):
        fake.moveL(START, 3.5, 1.0)
    target = [0.45, 0.10, 0.25, math.pi, 0.0, 0.0]
    assert fake.moveL(target, 0.25, 1.2, False)  # 0.11 m at 0.25 m/s, time x50
    assert fake.getActualTCPPose() == pytest.approx(target, abs=1e-9)
    assert not fake.moveL([2.0, 0.0, 0.3, math.pi, 0, 0], 0.25, 1.2)  # out of reach: refused
    fake.trigger_protective_stop()
    assert fake.isProtectiveStopped() and fake.getSafetyMode() == 3
    assert not fake.moveL(START, 0.25, 1.2)


def test_real_backend_without_controller_raises_runtime_error() -> None:
    """ur-rtde itself (no controller listens on 127.0.0.1:30004): RuntimeError at once, like the fake."""
    backend = RTDEArmBackend("127.0.0.1")
    with pytest.raises(RuntimeError, match="not connected"):
        backend.getActualTCPPose()
    arm = make_arm(backend, connect_timeout_s=5.0)
    with pytest.raises(RuntimeError, match="Could not connect"):
        arm.connect()


def test_move_reaches_target_and_reports_actual_pose() -> None:
    fake = FakeURController(initial_pose=START, time_scale=20.0)
    arm = make_arm(fake)
    arm.connect()
    target = [0.45, -0.08, 0.22, math.pi, 0.0, 0.0]
    reached = arm.move_l(target)
    assert reached == pytest.approx(target, abs=2e-3)
    names = [c[0] for c in fake.calls]
    assert "isPoseWithinSafetyLimits" in names and ("moveL" in names)
    move = next(c for c in fake.calls if c[0] == "moveL")
    assert move[1][1:] == (0.25, 1.2, True)  # configured speed/acceleration, asynchronous with our own wait


def test_protective_stop_before_and_during_motion() -> None:
    fake = FakeURController(initial_pose=START, time_scale=5.0)
    arm = make_arm(fake)
    arm.connect()
    fake.protective_stop_during_next_move(0.4)
    with pytest.raises(ProtectiveStopError, match="during the motion"):
        arm.move_l([0.45, 0.1, 0.30, math.pi, 0.0, 0.0])
    y = fake.getActualTCPPose()[1]
    assert 0.01 < y < 0.09  # frozen part-way
    with pytest.raises(ProtectiveStopError, match="protective stop"):
        arm.move_l(START)
    fake.clear_protective_stop()
    arm.move_l(START)


def test_unreachable_and_invalid_poses() -> None:
    fake = FakeURController(initial_pose=START, time_scale=20.0)
    arm = make_arm(fake)
    arm.connect()
    with pytest.raises(RobotSafetyError, match="safety limits"):
        arm.move_l([1.5, 0.0, 0.3, math.pi, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        arm.move_l([0.45, float("nan"), 0.3, math.pi, 0.0, 0.0])


def test_not_connected_and_refused_connection() -> None:
    fake = FakeURController()
    arm = make_arm(fake)
    with pytest.raises(RuntimeError, match="not connected"):
        arm.tcp_pose()
    fake.refuse_connection = True
    with pytest.raises(RuntimeError, match="Connection refused"):
        arm.connect()


def test_hung_controller_times_out_and_arm_is_marked_unusable() -> None:
    fake = FakeURController(initial_pose=START)
    arm = make_arm(fake, call_timeout_s=0.2)
    arm.connect()
    fake.hang_next_call_s = 1.0
    t0 = time.monotonic()
    with pytest.raises(CommandTimeoutError, match="did not answer"):
        arm.tcp_pose()
    assert time.monotonic() - t0 < 0.6
    with pytest.raises(CommandTimeoutError, match="unusable"):
        arm.tcp_pose()
    time.sleep(1.0)
    arm.disconnect()
    arm.connect()  # a fresh connection works again
    assert arm.tcp_pose() == pytest.approx(START)


def test_motion_that_never_finishes_is_stopped() -> None:
    fake = FakeURController(initial_pose=START, time_scale=0.01)  # a crawling arm
    arm = make_arm(fake, motion_timeout_margin_s=0.2)
    arm.connect()
    with pytest.raises(CommandTimeoutError, match="arm stopped"):
        arm.move_l([0.45, 0.05, 0.30, math.pi, 0.0, 0.0])
    assert fake.calls[-1][0] == "stopL" and not fake.moving()
