"""UR5Robotiq end to end with the fake controller, a real Modbus TCP gripper server and a rendered tag camera."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.robots.utils import make_robot_from_config
from lerobot.utils.errors import DeviceNotConnectedError
from process_output import OutputLines
from robot_cell import INTRINSICS, T_BASE_CAM_TRUE

from lerobot_dough.constants import DISPLAY_IMAGE_HW
from lerobot_dough.robots import DoughSim, DoughSimConfig, UR5Robotiq, UR5RobotiqConfig
from lerobot_dough.robots.calibration import CameraCalibration, solve_base_camera
from lerobot_dough.robots.errors import EmergencyStopActiveError, NotCalibratedError, ProtectiveStopError
from lerobot_dough.robots.geometry import (
    ImageCrop,
    PlaneMapper,
    pose_to_transform,
    rotation_angle_deg,
    tool_rotation,
)

HERE = Path(__file__).parent


def _true_calibration(robot: UR5Robotiq) -> None:
    """Store the ground-truth calibration (skips the tag procedure in tests that are about motion)."""
    from dataclasses import asdict

    intr = asdict(INTRINSICS)
    intr["dist"] = list(INTRINSICS.dist)
    CameraCalibration(
        T_base_cam=T_BASE_CAM_TRUE.tolist(),
        intrinsics=intr,
        num_views=0,
        residual_position_mm=0.0,
        residual_rotation_deg=0.0,
        reprojection_rms_px=0.0,
        tag_id=5,
        tag_size_m=0.06,
        T_ee_tag=robot.T_ee_tag.tolist(),
    ).save(robot.calibration_fpath)
    robot._load_calibration()


def _true_image_xy(pose: list[float]) -> np.ndarray:
    mapper = PlaneMapper(T_BASE_CAM_TRUE, INTRINSICS, ImageCrop.centered(1280, 720), 0.45)
    return mapper.base_to_image(np.asarray(pose[:3]))


def test_features_match_the_simulated_cell_and_factory_builds_both(tmp_path: Path) -> None:
    real = make_robot_from_config(UR5RobotiqConfig(calibration_dir=tmp_path))
    sim = make_robot_from_config(DoughSimConfig(calibration_dir=tmp_path))
    assert isinstance(real, UR5Robotiq) and isinstance(sim, DoughSim)
    assert real.observation_features == sim.observation_features
    assert (
        real.action_features
        == sim.action_features
        == dict.fromkeys(("x.pos", "y.pos", "gamma.pos", "d.pos"), float)
    )
    assert real.observation_features["front"] == (*DISPLAY_IMAGE_HW, 3)


def test_config_rejects_unsafe_values() -> None:
    with pytest.raises(ValueError, match="speed_m_s"):
        UR5RobotiqConfig(speed_m_s=1.0)
    with pytest.raises(ValueError, match="acceleration"):
        UR5RobotiqConfig(acceleration_m_s2=5.0)
    with pytest.raises(ValueError, match="workspace_z_m"):
        UR5RobotiqConfig(workspace_z_m=[0.4, 0.1])


def test_nothing_moves_before_connect_and_calibration(ur5_parts) -> None:
    robot, arm = ur5_parts["robot"], ur5_parts["arm"]
    action = {"x": 0.5, "y": 0.5, "gamma": 0, "d": 1.0}
    with pytest.raises(DeviceNotConnectedError):
        robot.send_action(action)
    robot.connect(calibrate=False)
    try:
        assert not robot.is_calibrated
        with pytest.raises(NotCalibratedError, match="lerobot-dough calibrate"):
            robot.send_action(action)
        assert not any(c[0] == "moveL" for c in arm.calls)
    finally:
        robot.disconnect()


def test_connect_runs_tag_calibration_then_clicks_land_on_the_pixel(ur5_parts) -> None:
    robot, arm, cfg = ur5_parts["robot"], ur5_parts["arm"], ur5_parts["config"]
    robot.connect()  # no calibration file: runs the AprilTag procedure (8 views)
    try:
        calib = robot.camera_calibration
        assert calib is not None and calib.num_views == 8
        T = calib.T_base_cam_array
        assert np.linalg.norm(T[:3, 3] - T_BASE_CAM_TRUE[:3, 3]) * 1000 < 2.0
        assert rotation_angle_deg(T[:3, :3], T_BASE_CAM_TRUE[:3, :3]) < 0.5
        assert robot.calibration_fpath.is_file()
        assert robot.calibration_fpath == cfg.calibration_dir / "default.json"
        assert CameraCalibration.load(robot.calibration_fpath).num_views == 8

        sent = robot.send_action({"x": 0.4, "y": 0.55, "gamma": 1, "d": 0.25})
        assert sent == pytest.approx({"x.pos": 0.4, "y.pos": 0.55, "gamma.pos": 1.0, "d.pos": 0.25})
        pose = arm.getActualTCPPose()
        assert pose[0] == pytest.approx(cfg.plane_x_m, abs=1e-3)
        err_px = np.abs((_true_image_xy(pose) - [0.4, 0.55]) * [960, 720])
        assert err_px.max() < 3.0  # true camera sees the TCP where the user clicked
        R_expected = tool_rotation(robot.tool_down, 1)
        assert rotation_angle_deg(pose_to_transform(pose)[:3, :3], R_expected) < 1.0
        status = robot.gripper.read_status()
        assert status.position == round(0.75 * cfg.gripper_closed_position)

        obs = robot.get_observation()
        assert set(obs) == set(robot.observation_features)
        assert obs["front"].shape == (*DISPLAY_IMAGE_HW, 3) and obs["front"].dtype == np.uint8
        assert [obs["x.pos"], obs["y.pos"], obs["gamma.pos"], obs["d.pos"]] == pytest.approx(
            [0.4, 0.55, 1.0, 0.25], abs=5e-3
        )
    finally:
        robot.disconnect()
    # A new instance loads the stored calibration and is calibrated without moving.
    again = UR5Robotiq(cfg, arm_backend=arm, gripper=robot.gripper, cameras=robot.cameras)
    assert again.is_calibrated


def test_clamping_is_reported_and_never_sent_unclamped(ur5_parts) -> None:
    robot, arm, cfg = ur5_parts["robot"], ur5_parts["arm"], ur5_parts["config"]
    _true_calibration(robot)
    robot.connect()
    try:
        sent = robot.send_action({"x": 1.7, "y": 0.5, "gamma": 0, "d": 1.4})
        report = robot.last_command
        assert (
            report.clamped
            and any("x=1.7" in r for r in report.reasons)
            and any("d=1.4" in r for r in report.reasons)
        )
        assert sent["x.pos"] <= cfg.workspace_x[1] + 1e-9 and sent["d.pos"] == 1.0
        # The top of the image maps above z_max: clamped in metres, the returned action re-projected.
        sent = robot.send_action({"x": 0.5, "y": 0.0, "gamma": 0, "d": 1.0})
        report = robot.last_command
        assert any("base z" in r for r in report.reasons)
        pose = arm.getActualTCPPose()
        assert pose[2] <= cfg.workspace_z_m[1] + 1e-3
        assert sent["y.pos"] > cfg.workspace_y[0]  # the image point actually reached, below the clicked one
        np.testing.assert_allclose(_true_image_xy(pose), [sent["x.pos"], sent["y.pos"]], atol=2e-3)
        moves = [c for c in arm.calls if c[0] == "moveL"]
        for c in moves:
            assert cfg.workspace_y_m[0] - 1e-9 <= c[1][0][1] <= cfg.workspace_y_m[1] + 1e-9
            assert cfg.workspace_z_m[0] - 1e-9 <= c[1][0][2] <= cfg.workspace_z_m[1] + 1e-9
    finally:
        robot.disconnect()


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ({"x": float("nan"), "y": 0.5, "gamma": 0, "d": 1}, "NaN"),
        ({"x": 0.5, "y": 0.5, "gamma": 2, "d": 1}, "gamma"),
        ({"x": 0.5, "y": 0.5, "d": 1}, "missing"),
        ({"x": 0.5, "y": 0.5, "gamma": 0, "d": 1, "z": 3}, "unknown"),
    ],
)
def test_invalid_actions_are_rejected_before_anything_moves(ur5_parts, action, match) -> None:
    robot, arm = ur5_parts["robot"], ur5_parts["arm"]
    _true_calibration(robot)
    robot.connect()
    try:
        with pytest.raises(ValueError, match=match):
            robot.send_action(action)
        assert not any(c[0] == "moveL" for c in arm.calls)
    finally:
        robot.disconnect()


def test_protective_stop_and_software_emergency_stop(ur5_parts) -> None:
    robot, arm, server = ur5_parts["robot"], ur5_parts["arm"], ur5_parts["server"]
    _true_calibration(robot)
    robot.connect()
    try:
        arm.protective_stop_during_next_move(0.5)
        with pytest.raises(ProtectiveStopError):
            robot.send_action({"x": 0.2, "y": 0.6, "gamma": 0, "d": 1.0})
        arm.clear_protective_stop()
        robot.send_action({"x": 0.5, "y": 0.5, "gamma": 0, "d": 1.0})
        assert robot.emergency_stop() == []
        assert arm.calls[-1][0] == "stopL"
        assert not (server.model.request[0] >> 3) & 1  # rGTO cleared: fingers stopped
        with pytest.raises(EmergencyStopActiveError):
            robot.send_action({"x": 0.5, "y": 0.5, "gamma": 0, "d": 1.0})
        robot.reset_emergency_stop()
        robot.send_action({"x": 0.5, "y": 0.5, "gamma": 0, "d": 0.5})
    finally:
        robot.disconnect()


def test_context_manager_stops_and_disconnects_on_ctrl_c(ur5_parts) -> None:
    robot, arm = ur5_parts["robot"], ur5_parts["arm"]
    _true_calibration(robot)
    with pytest.raises(KeyboardInterrupt), robot:
        robot.send_action({"x": 0.5, "y": 0.5, "gamma": 0, "d": 1.0})
        raise KeyboardInterrupt
    assert not robot.is_connected and not arm.isConnected()
    assert [c[0] for c in arm.calls][-2:] == ["stopL", "disconnect"]
    assert not robot.gripper.is_connected


@pytest.mark.parametrize("inherited", ["ignored", "own_handler"])
def test_sigint_is_live_while_connected_and_given_back_after(ur5_parts, inherited) -> None:
    """An inherited "ignore SIGINT" is lifted while connected and put back after; a deliberate handler is kept."""
    robot = ur5_parts["robot"]
    _true_calibration(robot)

    def own(signum, frame) -> None:  # a handler installed on purpose, e.g. LeRobot's
        pass

    at_start = signal.SIG_IGN if inherited == "ignored" else own
    before = signal.signal(signal.SIGINT, at_start)
    try:
        robot.connect()
        try:
            expected = signal.default_int_handler if inherited == "ignored" else own
            assert signal.getsignal(signal.SIGINT) is expected
        finally:
            robot.disconnect()
        assert signal.getsignal(signal.SIGINT) is at_start
    finally:
        signal.signal(signal.SIGINT, before)


# How the process moving the robot was started: from a terminal, or as a background job of a non-interactive shell
# (`cmd &`; also nohup and some CI runners), which starts it with SIGINT ignored. Set explicitly, so the test does
# not depend on how pytest itself was launched (a child inherits an ignored SIGINT).
_SIGINT_AT_START = {"terminal": "SIG_DFL", "background_job": "SIG_IGN"}
#: What the interrupted process raises: Ctrl-C a KeyboardInterrupt, SIGTERM/SIGHUP exit with 128 + the number.
_RAISED = {
    signal.SIGINT: "KeyboardInterrupt None",
    signal.SIGTERM: f"Terminated {128 + signal.SIGTERM}",
    signal.SIGHUP: f"Terminated {128 + signal.SIGHUP}",
}


def _signal_a_moving_robot(tmp_path: Path, started_as: str, sig: int, stop_hangs: bool = False) -> str:
    """Run a robot that moves back and forth in a subprocess, send it ``sig`` mid-motion; its report line.

    The report names the exception, the arm's last backend calls, whether robot and gripper are still connected
    and the gripper's go bit (rGTO) as the Modbus device last received it. ``stop_hangs``: the controller stops
    answering at the first ``stopL`` (the call never returns), and the process must exit all the same.
    """
    script = tmp_path / "run_robot.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import atexit, sys
            # Registered first, so it runs last: after Python joined every non-daemon thread.
            atexit.register(print, "EXITED", flush=True)
            sys.path.insert(0, {str(HERE)!r})
            from pathlib import Path
            import numpy as np
            from robot_cell import make_ur5_config, TagCamera, T_BASE_CAM_TRUE
            from robotiq_device import RobotiqServer
            from lerobot_dough.robots.ur5_robotiq import FakeURController, Robotiq3FGripper, UR5Robotiq
            from test_ur5_robotiq import _true_calibration

            class Controller(FakeURController):
                def stopL(self, *args):
                    self.hang_next_call_s = 3600.0 if {stop_hangs} else 0.0  # a controller that stopped answering
                    return super().stopL(*args)

            server = RobotiqServer().start()
            cfg = make_ur5_config(server.port, Path({str(tmp_path)!r}), speed_m_s=0.05, acceleration_m_s2=0.5)
            arm = Controller(time_scale=1.0)
            robot = UR5Robotiq(cfg, arm_backend=arm, gripper=Robotiq3FGripper("127.0.0.1", server.port),
                               cameras={{"front": TagCamera(cfg.cameras["front"], arm, np.eye(4), 0.06, 5)}})
            _true_calibration(robot)
            try:
                with robot:
                    i = 0
                    while True:
                        print("moving", flush=True)
                        robot.send_action({{"x": 0.3 + 0.4 * (i % 2), "y": 0.5, "gamma": 0, "d": 1.0}})
                        i += 1
            except BaseException as exc:
                names = [c[0] for c in arm.calls]
                go = (server.model.request[0] >> 3) & 1
                print("STOPPED", type(exc).__name__, getattr(exc, "code", None), names[-2:], robot.is_connected,
                      robot.gripper.is_connected, f"rGTO={{go}}", flush=True)
                raise
            """
        )
    )
    # The script imports this module, which imports from tests/ too.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(HERE.parent)])}
    # The dispositions survive exec, exactly as a shell passes them on.
    launcher = (
        f"import os, signal, sys; signal.signal(signal.SIGINT, signal.{_SIGINT_AT_START[started_as]}); "
        "signal.signal(signal.SIGTERM, signal.SIG_DFL); signal.signal(signal.SIGHUP, signal.SIG_DFL); "
        f"os.execv(sys.executable, [sys.executable, {str(script)!r}])"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", launcher], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    lines = OutputLines(proc)
    try:
        lines.until("moving", timeout=300)  # start-up (imports) is slow on a loaded machine
        time.sleep(0.5)
        proc.send_signal(sig)
        stopped = lines.until("STOPPED", timeout=60)
        # Not the process's end: the kernel then frees its large (torch) address space, which can take minutes on
        # a starved machine and says nothing about the robot. With a hung stopL, a non-daemon worker thread would
        # hold the interpreter here for the whole hour.
        lines.until("EXITED", timeout=60)
    finally:
        proc.kill()
        threading.Thread(target=proc.wait, daemon=True).start()  # reaped once the kernel is done
    return stopped + "".join(lines.seen)[-2000:]


@pytest.mark.parametrize("started_as", sorted(_SIGINT_AT_START))
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_real_signal_during_motion_stops_arm_and_fingers(tmp_path, started_as, sig) -> None:
    """Ctrl-C, SIGTERM or SIGHUP to a process moving the robot: arm and fingers stopped, every link closed."""
    report = _signal_a_moving_robot(tmp_path, started_as, sig)
    assert f"STOPPED {_RAISED[sig]} ['stopL', 'disconnect'] False False rGTO=0" in report, report


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_signal_with_a_hung_controller_still_stops_the_fingers_and_exits(tmp_path, sig) -> None:
    """The controller never answers the stop: the gripper is stopped anyway and the process exits."""
    report = _signal_a_moving_robot(tmp_path, "terminal", sig, stop_hangs=True)
    assert f"STOPPED {_RAISED[sig]} " in report, report
    stopped = report.splitlines()[0]
    # stopL was sent (and hangs); nothing reaches the arm after it, since it is marked unusable.
    assert "'stopL'] False False rGTO=0" in stopped, report
    assert "could not stop the arm" in report or "stopL: UR controller did not answer" in report, report


def test_calibration_from_views_matches_robot_procedure_inputs(ur5_parts) -> None:
    robot = ur5_parts["robot"]
    poses = robot.calibration_poses()
    assert len(poses) == 8
    cfg = ur5_parts["config"]
    for p in poses:
        assert p[0] == pytest.approx(cfg.plane_x_m)
        assert (
            cfg.workspace_y_m[0] < p[1] < cfg.workspace_y_m[1]
            and cfg.workspace_z_m[0] < p[2] < cfg.workspace_z_m[1]
        )
    with pytest.raises(Exception, match="at least"):
        solve_base_camera([], robot.T_ee_tag, robot.intrinsics, 0.06, 5)


def test_the_game_teleoperator_shows_the_ur5_camera_and_moves_the_arm(ur5_parts, tmp_path: Path) -> None:
    """LeRobot's loop order (observation, get_action, send_action; no send_feedback): the game shows this camera."""
    import json

    from websockets.sync.client import connect as ws_connect

    from lerobot_dough.robots.features import ACTION_KEYS, CAMERA_KEY, STATE_KEYS
    from lerobot_dough.teleoperators.dough_game import DoughGameConfig, DoughGameTeleop

    robot = ur5_parts["robot"]
    teleop = DoughGameTeleop(
        DoughGameConfig(
            port=0,
            db_path=tmp_path / "game.sqlite",
            calibration_dir=tmp_path / "teleop",
            action_timeout_s=0.3,
        )
    )
    _true_calibration(robot)
    teleop.connect()
    robot.connect()
    stop = threading.Event()
    sent: list[dict] = []

    def loop() -> None:
        while not stop.is_set():
            robot.get_observation()
            sent.append(robot.send_action(teleop.get_action()))

    def state(ws, pred) -> dict:
        for _ in range(400):
            msg = ws.recv(timeout=60)
            if isinstance(msg, str) and (data := json.loads(msg))["type"] == "state" and pred(data):
                return data
        raise AssertionError("no matching state")

    worker = threading.Thread(target=loop, daemon=True)
    try:
        first = robot.get_observation()
        assert teleop.get_action() == pytest.approx({k: first[k] for k in STATE_KEYS}, abs=1e-6)  # hold
        np.testing.assert_array_equal(teleop.bridge.observe().image, first[CAMERA_KEY])  # the UR5's camera
        worker.start()
        with ws_connect(teleop.url.replace("http", "ws") + "ws", open_timeout=60) as ws:
            state(ws, lambda s: s["gripper"] is not None and s["outage"] is None)
            ws.send(json.dumps({"type": "start", "name": "Ann", "mode": "free"}))
            state(ws, lambda s: s["session"] is not None)
            ws.send(json.dumps({"type": "click", "x": 0.4, "y": 0.55, "gamma": 1, "d": 0.25}))
            after = state(ws, lambda s: s["session"] and s["session"]["turn"] == 1 and not s["busy"])
        assert teleop.paired_robot is robot
        assert after["gripper"] == pytest.approx([0.4, 0.55, 1, 0.25], abs=5e-3)  # measured by the arm
        x, gamma = ACTION_KEYS[0], ACTION_KEYS[2]
        assert any(a[x] == pytest.approx(0.4) and a[gamma] == 1 for a in sent)
    finally:
        stop.set()
        if worker.is_alive():
            worker.join(timeout=30)
        teleop.disconnect()
        robot.disconnect()
