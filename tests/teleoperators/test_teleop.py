"""DoughGameTeleop as a LeRobot teleoperator: registration, and a LeRobot-style loop with the dough_sim robot."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.utils import make_teleoperator_from_config
from websockets.sync.client import connect as ws_connect

from lerobot_dough.robots import DoughSim, DoughSimConfig
from lerobot_dough.robots.features import ACTION_KEYS, CAMERA_KEY, STATE_KEYS
from lerobot_dough.teleoperators.dough_game import DoughGameConfig, DoughGameTeleop
from lerobot_dough.teleoperators.dough_game.teleop import NoCameraFrameError

#: The robots' action and state keys by the vector's names (the keys may carry LeRobot's ".pos" suffix).
A = dict(zip(("x", "y", "gamma", "d"), ACTION_KEYS, strict=True))
S = dict(zip(("x", "y", "gamma", "d"), STATE_KEYS, strict=True))


def _config(tmp_path, **kw) -> DoughGameConfig:
    return DoughGameConfig(port=0, db_path=tmp_path / "game.sqlite", calibration_dir=tmp_path / "calib", **kw)


def test_registered_and_built_by_lerobot(tmp_path) -> None:
    assert TeleoperatorConfig.get_choice_class("dough_game") is DoughGameConfig
    teleop = make_teleoperator_from_config(_config(tmp_path))
    assert isinstance(teleop, DoughGameTeleop)
    assert teleop.action_features == dict.fromkeys(ACTION_KEYS, float)
    assert not teleop.is_connected and teleop.is_calibrated
    with pytest.raises(ConnectionError):
        teleop.get_action()
    with pytest.raises(ValueError, match="action_timeout_s"):
        _config(tmp_path, action_timeout_s=0)


def _recv_state(ws, pred, limit: int = 400) -> dict:
    for _ in range(limit):
        msg = ws.recv(timeout=120)
        if isinstance(msg, bytes):
            continue
        data = json.loads(msg)
        if data["type"] == "state" and pred(data):
            return data
    raise AssertionError("no matching state")


def test_clicks_drive_a_lerobot_loop_with_the_sim_robot(tmp_path) -> None:
    robot = DoughSim(DoughSimConfig(seed=0, calibration_dir=tmp_path / "robot"))
    robot.connect()
    teleop = make_teleoperator_from_config(_config(tmp_path, action_timeout_s=0.3))
    teleop.connect()
    sent: list[dict] = []
    stop = threading.Event()

    observed = [0]

    def loop() -> None:  # what lerobot-dough record does every step (it calls send_feedback)
        while not stop.is_set():
            obs = robot.get_observation()
            observed[0] += 1
            teleop.send_feedback(obs)
            action = teleop.get_action()
            sent.append(robot.send_action(action))

    worker = threading.Thread(target=loop, daemon=True)
    worker.start()
    try:
        start_state = robot.get_observation()
        with ws_connect(teleop.url.replace("http", "ws") + "ws", open_timeout=60) as ws:
            _recv_state(ws, lambda s: s["gripper"] is not None)
            ws.send(json.dumps({"type": "start", "name": "Ann", "mode": "game"}))
            _recv_state(ws, lambda s: s["session"] is not None)
            ws.send(json.dumps({"type": "click", "x": 0.35, "y": 0.5, "gamma": -1, "d": 0.6}))
            state = _recv_state(ws, lambda s: s["session"] and s["session"]["turn"] == 1 and not s["busy"])
        assert state["gripper"][:2] == pytest.approx([0.35, 0.5], abs=0.02)
        assert state["gripper"][2] == -1
        clicked = [a for a in sent if abs(a[A["x"]] - 0.35) < 1e-6]
        assert clicked and clicked[0][A["gamma"]] == -1 and clicked[0][A["d"]] == pytest.approx(0.6)
        # Without clicks the loop gets the hold action: the robot stays where it is.
        held = sent[-1]
        assert held[A["x"]] == pytest.approx(0.35) and held[A["y"]] == pytest.approx(0.5)
        assert start_state[S["x"]] != pytest.approx(0.35)
        stop.set()
        worker.join(timeout=30)
        # The robot publishes each observation and the loop passes it on: each is shown once (+ start_state).
        assert teleop.bridge._seq == observed[0] + 1
    finally:
        stop.set()
        worker.join(timeout=30)
        teleop.disconnect()
        robot.disconnect()


def test_get_action_times_out_to_the_hold_action(tmp_path) -> None:
    teleop = DoughGameTeleop(_config(tmp_path, action_timeout_s=0.05, feedback_timeout_s=0.2))
    teleop.connect()
    try:
        # No robot of ours in this loop and no send_feedback: a clear error that names the fix, not a hang.
        with pytest.raises(NoCameraFrameError, match=r"dough_sim or ur5_robotiq.*send_feedback"):
            teleop.get_action()
        image = np.zeros((480, 640, 3), np.uint8)
        teleop.send_feedback(
            {**dict(zip(STATE_KEYS, (0.2, 0.4, 1.0, 0.5), strict=True)), CAMERA_KEY: image, "iou": 0.3}
        )
        t0 = time.monotonic()
        assert teleop.get_action() == pytest.approx(dict(zip(ACTION_KEYS, (0.2, 0.4, 1.0, 0.5), strict=True)))
        assert time.monotonic() - t0 < 5
        assert teleop.feedback["iou"] == 0.3
        with pytest.raises(KeyError, match="gamma"):
            teleop.send_feedback({S["x"]: 0.2, S["y"]: 0.4, CAMERA_KEY: image})
    finally:
        teleop.disconnect()


def test_feedback_only_source_ignores_the_robot_and_says_so(tmp_path) -> None:
    robot = DoughSim(DoughSimConfig(fidelity="fast", seed=0, calibration_dir=tmp_path / "robot"))
    robot.connect()
    teleop = DoughGameTeleop(
        _config(tmp_path, action_timeout_s=0.05, feedback_timeout_s=0.2, frame_source="feedback")
    )
    teleop.connect()
    try:
        robot.get_observation()
        with pytest.raises(NoCameraFrameError, match=r"frame_source=feedback.*lerobot-record"):
            teleop.get_action()
    finally:
        teleop.disconnect()
        robot.disconnect()
    with pytest.raises(ValueError, match="frame_source"):
        _config(tmp_path, frame_source="webcam")


def test_robot_frames_reach_the_page_without_send_feedback(tmp_path) -> None:
    """LeRobot's own loops call no send_feedback: the game shows the observations of the robot it runs with."""
    robot = DoughSim(DoughSimConfig(fidelity="fast", seed=0, calibration_dir=tmp_path / "robot"))
    other = DoughSim(DoughSimConfig(fidelity="fast", seed=1, calibration_dir=tmp_path / "robot"))
    teleop = make_teleoperator_from_config(_config(tmp_path, action_timeout_s=0.3))
    teleop.connect()  # lerobot-record connects the teleoperator first
    robot.connect()
    other.connect()
    sent: list[dict] = []
    stop = threading.Event()

    def loop() -> None:  # lerobot-record's and lerobot-teleoperate's loop body, as LeRobot 0.6.1 has it
        while not stop.is_set():
            robot.get_observation()
            action = teleop.get_action()
            sent.append(robot.send_action(action))

    worker = threading.Thread(target=loop, daemon=True)
    worker.start()
    try:
        with ws_connect(teleop.url.replace("http", "ws") + "ws", open_timeout=60) as ws:
            _recv_state(ws, lambda s: s["gripper"] is not None and s["outage"] is None)
            other.get_observation()  # a second robot in the process is ignored, not mixed in
            ws.send(json.dumps({"type": "start", "name": "Ann", "mode": "free"}))
            _recv_state(ws, lambda s: s["session"] is not None)
            ws.send(json.dumps({"type": "click", "x": 0.6, "y": 0.45, "gamma": 1, "d": 0.3}))
            state = _recv_state(ws, lambda s: s["session"] and s["session"]["turn"] == 1 and not s["busy"])
        assert teleop.paired_robot is robot
        assert state["gripper"] == pytest.approx([0.6, 0.45, 1, 0.3], abs=0.02)
        clicked = [a for a in sent if abs(a[A["x"]] - 0.6) < 1e-6]
        assert clicked and clicked[0][A["gamma"]] == 1 and clicked[0][A["d"]] == pytest.approx(0.3)
    finally:
        stop.set()
        worker.join(timeout=30)
        teleop.disconnect()
        robot.disconnect()
        other.disconnect()
    # Disconnected: the robot's observations go nowhere.
    assert teleop.paired_robot is None
