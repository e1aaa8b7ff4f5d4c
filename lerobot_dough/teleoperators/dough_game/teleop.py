"""``DoughGameTeleop``: the web game as a LeRobot ``Teleoperator`` (``--teleop.type=dough_game``).

``connect()`` starts the web server. The page shows the robot's camera image and state: every observation of
the dough robot that the same process drives (``dough_sim``, ``ur5_robotiq``; they publish each
``get_observation()`` through ``lerobot_dough.robots.observation_hub``), so LeRobot's unmodified
``lerobot-record`` and ``lerobot-teleoperate`` loops work, and whatever a loop passes to
``send_feedback(observation)`` (the same observation is shown once). ``get_action()`` returns the player's next
click as the robots' action dict (``ACTION_KEYS``). The game's turns, goals and scores work as in
``lerobot-dough play``; recording is the loop's job (``lerobot-record`` or ``lerobot-dough record``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator

from lerobot_dough.constants import DISPLAY_IMAGE_HW
from lerobot_dough.robots.features import ACTION_KEYS, CAMERA_KEY, STATE_KEYS
from lerobot_dough.teleoperators.dough_game.backend import BridgeBackend, observation_from_robot
from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig

logger = logging.getLogger(__name__)

#: LeRobot's record loop warns on every step that runs below its fps; with a click teleoperator each step
#: lasts until the player clicks, so the warning says nothing (it is dropped while the game is connected).
_SLOW_LOOP_WARNING = "Record loop is running slower"


class NoCameraFrameError(RuntimeError):
    """The teleoperator has nothing to show the player: no frame source delivered an observation."""


class _DropSlowLoopWarning(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(_SLOW_LOOP_WARNING)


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
        #: The robot whose observations are shown (frame_source=robot: the first one that published).
        self.paired_robot: Any = None
        self._unsubscribe: Callable[[], None] | None = None
        self._log_filter: logging.Filter | None = None
        self._last_robot_image: Any = None  # the robot's last published image (not fed twice)
        self._ignored_robots: set[int] = set()

    @property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_KEYS, float)

    @property
    def feedback_features(self) -> dict[str, Any]:
        return {**dict.fromkeys(STATE_KEYS, float), CAMERA_KEY: (*DISPLAY_IMAGE_HW, 3)}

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
        if self.config.frame_source == "robot":
            from lerobot_dough.robots.observation_hub import subscribe

            self._unsubscribe = subscribe(self._on_robot_observation)
        self._log_filter = _DropSlowLoopWarning()
        logging.getLogger().addFilter(self._log_filter)
        logger.info("dough game teleoperator: open %s in a browser", self.server.url)

    def _on_robot_observation(self, robot: Any, observation: Mapping[str, Any]) -> None:
        if self.paired_robot is None:
            self.paired_robot = robot
            logger.info("dough game teleoperator: showing the camera of %s", robot)
        elif robot is not self.paired_robot:
            if id(robot) not in self._ignored_robots:
                self._ignored_robots.add(id(robot))
                logger.warning(
                    "dough game teleoperator: ignoring %s; it shows %s (the first robot that sent a frame)",
                    robot,
                    self.paired_robot,
                )
            return
        camera_key = getattr(getattr(robot, "config", None), "camera_key", None)
        self._show(observation, camera_key, from_robot=True)

    def _show(self, observation: Mapping[str, Any], camera_key: str | None, from_robot: bool) -> None:
        key = camera_key
        if key is None:
            key = next((k for k, v in observation.items() if isinstance(v, np.ndarray) and v.ndim == 3), None)
        raw = observation.get(key) if key is not None else None
        if not from_robot and raw is not None and raw is self._last_robot_image:
            return  # the robot published it and the loop passes it on: one frame, not two
        seen = observation_from_robot(dict(observation), camera_key)
        if from_robot:
            self._last_robot_image = raw
        # A copy: the page keeps showing this frame while the robot may reuse its buffer.
        self.bridge.feed(type(seen)(seen.image.copy(), seen.state.copy()))

    def get_action(self) -> dict[str, float]:
        """The player's next click (blocks up to ``action_timeout_s``; then the hold action)."""
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        if not self.bridge.wait_first_frame(self.config.feedback_timeout_s):
            raise NoCameraFrameError(self._no_frame_message())
        action = self.bridge.take_action(self.config.action_timeout_s)
        if action is None:
            action = self.bridge.hold_action()
            assert action is not None  # there is an observation to hold
        return {name: float(v) for name, v in zip(ACTION_KEYS, action, strict=True)}

    def _no_frame_message(self) -> str:
        waited = f"dough_game got no camera frame within {self.config.feedback_timeout_s:g} s"
        if self.config.frame_source == "robot":
            return (
                f"{waited}: it shows the observations of a dough robot driven by this process "
                "(--robot.type=dough_sim or ur5_robotiq under lerobot-record / lerobot-teleoperate) or what "
                "the loop passes to send_feedback(observation); this loop did neither. Use a dough robot, or "
                "call teleop.send_feedback(robot.get_observation()) before get_action()."
            )
        return (
            f"{waited}: with --teleop.frame_source=feedback the loop must call "
            "teleop.send_feedback(robot.get_observation()) before get_action(); LeRobot's lerobot-record and "
            "lerobot-teleoperate do not, so leave --teleop.frame_source at its default (robot) with them."
        )

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """Show a robot observation (camera image + the state keys) in the browser; other values are kept in
        ``feedback`` (e.g. a loop's reward)."""
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        has_image = any(isinstance(v, np.ndarray) and v.ndim == 3 for v in feedback.values())
        if has_image:
            self._show(feedback, None, from_robot=False)
        self.feedback.update({k: v for k, v in feedback.items() if not isinstance(v, np.ndarray)})

    def disconnect(self) -> None:
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected")
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        if self._log_filter is not None:
            logging.getLogger().removeFilter(self._log_filter)
            self._log_filter = None
        self.paired_robot = None
        self.bridge.disconnect()
        self.server.stop()
        self.server = None
        self.game = None
