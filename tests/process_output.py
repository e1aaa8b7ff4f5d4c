"""Waiting for a subprocess's output lines with a deadline (tests that talk to a running console script)."""

from __future__ import annotations

import queue
import subprocess
import threading
import time


class OutputLines:
    """Reads ``proc``'s stdout on a thread, so that waiting for a line can time out."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        self.proc = proc
        self.seen: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        # A thread reads: select() on a buffered text pipe misses lines already in Python's buffer.
        threading.Thread(target=lambda: [self._lines.put(x) for x in proc.stdout], daemon=True).start()

    def until(self, needle: str, timeout: float) -> str:
        """The next line that contains ``needle`` (fails with the output so far)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._lines.get(timeout=min(1.0, max(deadline - time.monotonic(), 0.01)))
            except queue.Empty:
                if self.proc.poll() is not None and self._lines.empty():
                    break
                continue
            self.seen.append(line)
            if needle in line:
                return line
        raise AssertionError(
            f"{needle!r} not printed (waited up to {timeout} s; exit {self.proc.poll()}):\n{''.join(self.seen)[-5000:]}"
        )
