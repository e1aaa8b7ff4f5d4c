"""Run LeRobot's stock ``lerobot-record`` with a tiny scripted teleoperator (registered here, in this process).

Usage: python stock_record_run.py <lerobot-record arguments...>. The teleoperator replays a fixed list of
absolute <x, y, gamma, d> actions, so the stock loop can drive ``--robot.type=dough_sim`` headless.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from lerobot.teleoperators.config import TeleoperatorConfig
from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_dough.robots.features import ACTION_KEYS, robot_action_dict

ACTIONS = [(0.45, 0.6, 0, 0.0), (0.55, 0.68, 1, 0.5), (0.5, 0.5, -1, 1.0)]


@TeleoperatorConfig.register_subclass("scripted_test")
@dataclass
class ScriptedTestConfig(TeleoperatorConfig):
    pass


class ScriptedTest(Teleoperator):
    config_class = ScriptedTestConfig
    name = "scripted_test"

    def __init__(self, config: ScriptedTestConfig) -> None:
        super().__init__(config)
        self._connected = False
        self._i = 0

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_KEYS, float)

    @property
    def feedback_features(self) -> dict[str, Any]:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_action(self) -> dict[str, float]:
        a = ACTIONS[self._i % len(ACTIONS)]
        self._i += 1
        return robot_action_dict(a)  # the robot's keys: lerobot-record records the teleoperator's dict

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass

    def disconnect(self) -> None:
        self._connected = False


if __name__ == "__main__":
    from lerobot.scripts.lerobot_record import main

    sys.argv = ["lerobot-record", *sys.argv[1:]]
    main()
