"""Configuration of the gamified web UI, registered with LeRobot as ``--teleop.type=dough_game``."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path

from lerobot.teleoperators.config import TeleoperatorConfig

#: Where the leaderboard and the survey answers live unless told otherwise (relative to the working folder).
DEFAULT_DB_PATH = Path("outputs/dough_game/game.sqlite")
#: Game modes: the 5-goal game, free practice (no goal, thesis 5.1) and DAgger-style correction (thesis 8.1).
MODES: tuple[str, ...] = ("game", "free", "correction")
#: Where the teleoperator's camera frames come from (``--teleop.frame_source``): ``robot`` = the dough robot
#: (``dough_sim``, ``ur5_robotiq``) that the same process drives, as in ``lerobot-record`` and
#: ``lerobot-teleoperate``, plus whatever a loop passes to ``send_feedback()``; ``feedback`` = only the latter.
FRAME_SOURCES: tuple[str, ...] = ("robot", "feedback")


def is_loopback(host: str) -> bool:
    """True for addresses that only this machine can reach (127.0.0.0/8, ::1, "localhost")."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(kw_only=True)
class ServerSettings:
    """Web-server options shared by ``lerobot-dough play`` and the teleoperator."""

    # Interface to bind. Anything but loopback exposes the robot on a network and then needs ``token``.
    host: str = "127.0.0.1"
    # TCP port; 0 picks a free one (the chosen port is logged and available as ``GameServer.port``).
    port: int = 8765
    # Shared secret checked on every HTTP request and WebSocket (query ``?token=``, header or cookie).
    token: str | None = None
    # Rate at which frames are pushed to browsers (a new JPEG is only sent when the image changed).
    fps: float = 15.0
    # JPEG quality of the frames sent to browsers (10 .. 100).
    jpeg_quality: int = 80
    # Running score refresh period (thesis 5.1.1: every second).
    score_period_s: float = 1.0
    # SQLite file of the leaderboard and the survey (survives restarts).
    db_path: Path = DEFAULT_DB_PATH

    def validate(self) -> None:
        """Refuse settings that would be unsafe or meaningless, naming the problem."""
        if not is_loopback(self.host) and not self.token:
            raise ValueError(
                f"Binding the game to {self.host!r} exposes the robot on a network: pass --token=<secret> "
                "(players then open http://<host>:<port>/?token=<secret>)."
            )
        if self.token is not None and len(self.token) < 8:
            raise ValueError("The token must be at least 8 characters long.")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in [0, 65535], got {self.port}.")
        if not 0.5 <= self.fps <= 60:
            raise ValueError(f"fps must be in [0.5, 60], got {self.fps}.")
        if not 10 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [10, 100], got {self.jpeg_quality}.")
        if self.score_period_s <= 0:
            raise ValueError(f"score_period_s must be positive, got {self.score_period_s}.")


@TeleoperatorConfig.register_subclass("dough_game")
@dataclass(kw_only=True)
class DoughGameConfig(ServerSettings, TeleoperatorConfig):
    """The web UI as a teleoperator: the player sees the robot's camera image, the clicks become actions.

    The frames are every observation of the dough robot that the same process drives (``frame_source=robot``:
    ``lerobot-record`` and ``lerobot-teleoperate`` as they are), and what a loop passes to
    ``send_feedback(observation)``. ``get_action()`` blocks until the player clicks (at most
    ``action_timeout_s``; then it returns the hold action, so the robot stays put).

    ``ServerSettings`` comes first among the bases because draccus looks up an inherited field's ``--help``
    text in the first base only; ``TeleoperatorConfig``'s two fields are re-declared here (same defaults) to
    describe them.
    """

    # Name of this teleoperator (LeRobot names its calibration file after it; the web UI needs none).
    id: str | None = None
    # Directory of the calibration file (unused by the web UI).
    calibration_dir: Path | None = None
    # Longest wait in ``get_action()`` for a click; ``None`` waits forever.
    action_timeout_s: float | None = 60.0
    # A click that sees no new frame from the loop within this time is reported as a robot outage.
    feedback_timeout_s: float = 10.0
    # Camera frames: robot (the dough robot this process drives, e.g. under lerobot-record, plus
    # send_feedback()) | feedback (only what the loop passes to send_feedback()).
    frame_source: str = "robot"

    def __post_init__(self) -> None:
        self.db_path = Path(self.db_path)
        if self.action_timeout_s is not None and self.action_timeout_s <= 0:
            raise ValueError(
                f"action_timeout_s must be positive (or None to wait forever), got {self.action_timeout_s}"
            )
        if self.feedback_timeout_s <= 0:
            raise ValueError(f"feedback_timeout_s must be positive, got {self.feedback_timeout_s}")
        if self.frame_source not in FRAME_SOURCES:
            raise ValueError(f"frame_source must be one of {list(FRAME_SOURCES)}, got {self.frame_source!r}")
        self.validate()
