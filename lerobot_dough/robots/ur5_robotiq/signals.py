"""Signal handling around a connected robot: Ctrl-C always reaches a moving arm, and cleanup is never cut in half.

A process started with SIGINT ignored keeps that setting: POSIX shells start the background jobs of a
non-interactive script (``cmd &``) that way, and ``nohup``, CI runners and some launchers do the same. Python then
never raises ``KeyboardInterrupt``, so a Ctrl-C (in a shell without job control it reaches the whole process
group) or a ``kill -INT`` would leave the arm moving. ``SigintWhileConnected`` turns SIGINT back on while the
robot is connected.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Iterator

logger = logging.getLogger(__name__)


def _in_main_thread() -> bool:
    # Python only installs signal handlers from the main thread.
    return threading.current_thread() is threading.main_thread()


class SigintWhileConnected:
    """While enabled, SIGINT raises ``KeyboardInterrupt`` even if the process was started with SIGINT ignored.

    Only an inherited ``SIG_IGN`` is replaced: a handler someone installed on purpose (LeRobot's, the game
    server's) is left alone. ``restore()`` puts the ignored state back.
    """

    def __init__(self) -> None:
        self._replaced_ignore = False

    def enable(self) -> None:
        if self._replaced_ignore or not _in_main_thread():
            return
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            self._replaced_ignore = True
            logger.info("SIGINT was ignored by the launching process; Ctrl-C stops the robot while connected")

    def restore(self) -> None:
        if not self._replaced_ignore or not _in_main_thread():
            return
        self._replaced_ignore = False
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # nobody changed it since
            signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM until the block finishes (cleanup must not be cut in half), then re-deliver."""
    if not _in_main_thread():
        yield
        return
    received: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, lambda signum, _frame: received.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if received:
            if received[0] == signal.SIGINT:
                raise KeyboardInterrupt
            signal.raise_signal(received[0])
