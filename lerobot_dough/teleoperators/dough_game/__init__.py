"""The gamified click UI (thesis 5.1) as a LeRobot teleoperator: web app, leaderboard, survey, correction mode.

``DoughGameConfig`` is imported eagerly (registration); the device class is looked up lazily by LeRobot's
``make_device_from_device_class`` (config name minus ``Config`` -> ``DoughGame``), an alias of
``DoughGameTeleop``.
"""

from __future__ import annotations

from typing import Any

from lerobot_dough.teleoperators.dough_game.config import DoughGameConfig

__all__ = ["DoughGame", "DoughGameConfig", "DoughGameTeleop"]


def __getattr__(name: str) -> Any:
    if name in {"DoughGame", "DoughGameTeleop"}:
        from lerobot_dough.teleoperators.dough_game.teleop import DoughGameTeleop

        return DoughGameTeleop
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
