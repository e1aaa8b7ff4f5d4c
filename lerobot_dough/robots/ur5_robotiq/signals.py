"""Signal handling around a connected robot: Ctrl-C, SIGTERM and SIGHUP always stop a moving arm, and cleanup is
never cut in half.

Two ways a signal can leave the arm moving:

- SIGTERM (``kill``, ``systemd``, ``docker stop``, a CI runner's cancel) and SIGHUP (the terminal closed) end a
  Python process at once by default: no ``finally``, no ``with`` exit, no stop command.
- A process started with SIGINT ignored keeps that setting: POSIX shells start the background jobs of a
  non-interactive script (``cmd &``) that way, and ``nohup``, CI runners and some launchers do the same. Python
  then never raises ``KeyboardInterrupt``, so a Ctrl-C (in a shell without job control it reaches the whole
  process group) or a ``kill -INT`` would be lost.

``StopSignalsWhileConnected`` turns both into exceptions while the robot is connected: SIGINT raises
``KeyboardInterrupt``, SIGTERM and SIGHUP raise ``Terminated`` (a ``SystemExit`` with the shell's status
128 + signal number). Either unwinds through the motion (which stops the arm and the fingers) and
``disconnect()``. An ignored SIGTERM or SIGHUP (``nohup``) is left ignored: the process then carries on, in
control of the arm.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

logger = logging.getLogger(__name__)

#: Signals that end the process by default and so get a handler that raises ``Terminated`` while connected.
TERMINATING_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Terminated(SystemExit):
    """SIGTERM or SIGHUP arrived while the robot was connected; exits with status 128 + the signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum

    def __str__(self) -> str:
        return f"{signal.Signals(self.signum).name} received: the robot was stopped"


def _raise_terminated(signum: int, _frame: Any) -> None:
    raise Terminated(signum)


def _in_main_thread() -> bool:
    # Python only installs signal handlers from the main thread.
    return threading.current_thread() is threading.main_thread()


class StopSignalsWhileConnected:
    """While enabled, SIGINT, SIGTERM and SIGHUP raise in the main thread instead of being lost or killing it.

    Replaced are only an inherited ``SIG_IGN`` of SIGINT and the default action (``SIG_DFL``) of each: a handler
    someone installed on purpose (LeRobot's ``ProcessSignalHandler``, the game server's) is left alone, and so
    is an ignored SIGTERM or SIGHUP. ``restore()`` puts back what was there, unless someone changed it since.
    """

    def __init__(self) -> None:
        self._replaced: dict[int, Any] = {}  # signal -> the handler it had before

    def enable(self) -> None:
        if self._replaced or not _in_main_thread():
            return
        plan: list[tuple[int, tuple[Any, ...], Callable[..., Any]]] = [
            (signal.SIGINT, (signal.SIG_IGN, signal.SIG_DFL), signal.default_int_handler),
            *((sig, (signal.SIG_DFL,), _raise_terminated) for sig in TERMINATING_SIGNALS),
        ]
        for sig, replaceable, handler in plan:
            before = signal.getsignal(sig)
            if before in replaceable:
                signal.signal(sig, handler)
                self._replaced[sig] = before
        if self._replaced.get(signal.SIGINT) is signal.SIG_IGN:
            logger.info("SIGINT was ignored by the launching process; Ctrl-C stops the robot while connected")

    def restore(self) -> None:
        if not self._replaced or not _in_main_thread():
            return
        replaced, self._replaced = self._replaced, {}
        for sig, before in replaced.items():
            ours = signal.default_int_handler if sig == signal.SIGINT else _raise_terminated
            if signal.getsignal(sig) is ours:  # nobody changed it since
                signal.signal(sig, before)


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM/SIGHUP until the block finishes (cleanup must not be cut in half), then re-deliver."""
    if not _in_main_thread():
        yield
        return
    received: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, *TERMINATING_SIGNALS)}
    for sig in previous:
        signal.signal(sig, lambda signum, _frame: received.append(signum))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if received:  # to the handler it was held from (KeyboardInterrupt, Terminated, LeRobot's, ...)
            signal.raise_signal(received[0])
