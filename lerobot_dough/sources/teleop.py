"""A LeRobot teleoperator (``--teleop.type=...``, e.g. ``dough_game``) as an action source."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lerobot.teleoperators.config import TeleoperatorConfig

from lerobot_dough.envs.episode import Observation


class Teleoperator:
    """Shows the teleoperator the robot's observation (``send_feedback``), then takes its action: a
    robot action dict (``robots.features.ACTION_KEYS``), handed to the robot as it is (the robot validates it)."""

    def __init__(self, config: TeleoperatorConfig, name: str = "teleop") -> None:
        from lerobot.teleoperators.utils import make_teleoperator_from_config

        self.name = name
        self.teleop = make_teleoperator_from_config(config)
        self.teleop.connect()

    def reset(self) -> None:
        pass

    def act(self, observation: Observation) -> Mapping[str, Any]:
        if self.teleop.feedback_features:
            self.teleop.send_feedback(dict(observation.raw or {}))
        return self.teleop.get_action()

    def close(self) -> None:
        if self.teleop.is_connected:
            self.teleop.disconnect()
