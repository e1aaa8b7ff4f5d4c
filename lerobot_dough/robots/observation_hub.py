"""Every observation a dough robot returns, handed to the in-process subscribers (the game teleoperator).

LeRobot 0.6.1's ``lerobot-record`` and ``lerobot-teleoperate`` pass a teleoperator the robot's observation
(``send_feedback``) for one robot type only. A teleoperator that must show the camera image (``dough_game``)
subscribes here instead: each call of ``get_observation()`` of ``dough_sim`` or ``ur5_robotiq`` publishes the
dict it returns, so the player clicks on exactly the frame that the loop records with the click.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

logger = logging.getLogger(__name__)

#: A subscriber: (the robot, the observation dict it returned). It must not modify the dict.
Subscriber = Callable[[Any, Mapping[str, Any]], None]

_lock = threading.Lock()
_subscribers: list[Subscriber] = []


def subscribe(callback: Subscriber) -> Callable[[], None]:
    """Receive every published observation from now on; returns the function that unsubscribes."""
    with _lock:
        _subscribers.append(callback)

    def unsubscribe() -> None:
        with _lock:
            if callback in _subscribers:
                _subscribers.remove(callback)

    return unsubscribe


def publish(robot: Any, observation: Mapping[str, Any]) -> None:
    """Hand ``observation`` of ``robot`` to every subscriber (a failing subscriber never stops the robot)."""
    with _lock:
        subscribers = list(_subscribers)
    for callback in subscribers:
        try:
            callback(robot, observation)
        except Exception:
            logger.exception("observation subscriber %r failed", callback)
