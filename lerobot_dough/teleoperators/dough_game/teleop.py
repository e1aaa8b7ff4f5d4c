"""``DoughGameTeleop``: the web game as a LeRobot ``Teleoperator`` (``--teleop.type=dough_game``).

``connect()`` starts the web server; a LeRobot loop then calls ``send_feedback(observation)`` with the robot's
observation (camera image + state) and ``get_action()``, which returns the player's next click as
``{"x", "y", "gamma", "d"}``. The game's turns, goals and scores work as in ``lerobot-dough play``; recording
is the loop's job (``lerobot-record`` or ``lerobot-dough record``).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_dough.constants import ACTION_NAMES, DISPLAY_IMAGE_HW, STATE_NAMES
from lerobot_dough.teleoperators.dough_game.backend import BridgeBackend, observation_from_robot
from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig

logger = logging.getLogger(__name__)


class DoughGameTeleop(Teleoperator):
    """Player clicks in the browser -> absolute actions <x, y, gamma, d> for a dough robot."""

    config_class = DoughGameConfig
    name = "dough_game"

    def __init__(self, config: DoughGameConfig, proposer: Any = None):
        super().__init__(config)
        self.config = config
        self.proposer = proposer
        self.bridge = BridgeBackend(feedback_timeout_s=config.feedback_timeout_s)
        self.game: Any = None
        self.server: Any = None
        #: Latest values pushed with send_feedback that are not part of an observation (e.g. a loop's reward).
        self.feedback: dict[str, Any] = {}

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_NAMES, float)

    @property
    def feedback_features(self) -> dict[str, Any]:
        return {**dict.fromkeys(STATE_NAMES, float), "front": (*DISPLAY_IMAGE_HW, 3)}

    @property
    def is_connected(self) -> bool:
        return self.server is not None

    @property
    def is_calibrated(self) -> bool:
        return True  # nothing to calibrate: a browser

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    @property
    def url(self) -> str:
        if self.server is None:
            raise ConnectionError("DoughGameTeleop is not connected; call connect() first")
        return self.server.url

    def connect(self, calibrate: bool = True) -> None:
        from lerobot_dough.teleoperators.dough_game.game import GameController
        from lerobot_dough.teleoperators.dough_game.server import GameServer
        from lerobot_dough.teleoperators.dough_game.store import GameStore

        if self.is_connected:
            raise RuntimeError(f"{self} is already connected")
        self.game = GameController(
            self.bridge,
            GameStore(self.config.db_path),
            recorder=None,
            proposer=self.proposer,
            reset_on_start=False,
        )
        self.server = GameServer(self.game, self.config).start()
        logger.info("dough game teleoperator: open %s in a browser", self.server.url)

    def get_action(self) -> dict[str, float]:
        """The player's next click (blocks up to ``action_timeout_s``; then the hold action)."""
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        action = self.bridge.take_action(self.config.action_timeout_s)
        if action is None:
            action = self.bridge.hold_action()
            if action is None:
                raise TimeoutError(
                    f"no click within {self.config.action_timeout_s} s and no observation to hold: "
                    "call send_feedback(observation) before get_action()"
                )
        return {name: float(v) for name, v in zip(ACTION_NAMES, action, strict=True)}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """Show a robot observation (camera image + state x, y, gamma, d) in the browser."""
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        has_image = any(isinstance(v, np.ndarray) and v.ndim == 3 for v in feedback.values())
        if has_image:
            self.bridge.feed(observation_from_robot(feedback))
        self.feedback.update({k: v for k, v in feedback.items() if not isinstance(v, np.ndarray)})

    def disconnect(self) -> None:
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        self.bridge.disconnect()
        self.server.stop()
        self.server = None
        self.game = None
