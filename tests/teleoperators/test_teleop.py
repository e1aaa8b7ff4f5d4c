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
from lerobot_dough.teleoperators.dough_game import DoughGameConfig, DoughGameTeleop


def _config(tmp_path, **kw) -> DoughGameConfig:
    return DoughGameConfig(port=0, db_path=tmp_path / "game.sqlite", calibration_dir=tmp_path / "calib", **kw)


def test_registered_and_built_by_lerobot(tmp_path) -> None:
    assert TeleoperatorConfig.get_choice_class("dough_game") is DoughGameConfig
    teleop = make_teleoperator_from_config(_config(tmp_path))
    assert isinstance(teleop, DoughGameTeleop)
    assert teleop.action_features == {"x": float, "y": float, "gamma": float, "d": float}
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

    def loop() -> None:  # what lerobot-teleoperate / lerobot-dough record do every step
        while not stop.is_set():
            obs = robot.get_observation()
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
        clicked = [a for a in sent if abs(a["x.pos"] - 0.35) < 1e-6]
        assert clicked and clicked[0]["gamma.pos"] == -1 and clicked[0]["d.pos"] == pytest.approx(0.6)
        # Without clicks the loop gets the hold action: the robot stays where it is.
        held = sent[-1]
        assert held["x.pos"] == pytest.approx(0.35) and held["y.pos"] == pytest.approx(0.5)
        assert start_state["x.pos"] != pytest.approx(0.35)
    finally:
        stop.set()
        worker.join(timeout=30)
        teleop.disconnect()
        robot.disconnect()


def test_get_action_times_out_to_the_hold_action(tmp_path) -> None:
    teleop = DoughGameTeleop(_config(tmp_path, action_timeout_s=0.05))
    teleop.connect()
    try:
        with pytest.raises(TimeoutError, match="send_feedback"):
            teleop.get_action()
        image = np.zeros((480, 640, 3), np.uint8)
        teleop.send_feedback({"x": 0.2, "y": 0.4, "gamma": 1.0, "d": 0.5, "front": image, "iou": 0.3})
        t0 = time.monotonic()
        assert teleop.get_action() == pytest.approx({"x": 0.2, "y": 0.4, "gamma": 1.0, "d": 0.5})
        assert time.monotonic() - t0 < 5
        assert teleop.feedback["iou"] == 0.3
        with pytest.raises(KeyError, match="gamma"):
            teleop.send_feedback({"x": 0.2, "y": 0.4, "front": image})
    finally:
        teleop.disconnect()
