"""Helpers of the game tests: a backend that can be unplugged and a WebSocket reader."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from lerobot_dough.teleoperators.dough_game.backend import CellObservation


class FlakyBackend:
    """Wraps a real backend; while ``down`` is set every call fails like an unplugged robot."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.live = inner.live
        self.down = False

    def _check(self) -> None:
        if self.down:
            raise ConnectionError("robot controller not reachable")

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    def reset(self, seed: int | None = None) -> CellObservation:
        self._check()
        return self.inner.reset(seed)

    def observe(self) -> CellObservation:
        self._check()
        return self.inner.observe()

    def act(self, action: np.ndarray) -> CellObservation:
        self._check()
        return self.inner.act(action)


class WsDriver:
    """Reads a game WebSocket until a message matches; frames (binary) are counted."""

    def __init__(self, ws: Any):
        self.ws = ws
        self.frames = 0
        self.last_state: dict[str, Any] | None = None

    def send(self, **msg: Any) -> None:
        self.ws.send_text(json.dumps(msg))

    def until(self, pred: Callable[[dict[str, Any]], bool], limit: int = 400) -> dict[str, Any]:
        for _ in range(limit):
            message = self.ws.receive()
            if message.get("bytes") is not None:
                self.frames += 1
                continue
            if message.get("text") is None:
                raise AssertionError(f"socket closed: {message}")
            msg = json.loads(message["text"])
            if msg["type"] == "state":
                self.last_state = msg
            if pred(msg):
                return msg
        raise AssertionError(f"no matching message among {limit}; last state {self.last_state}")

    def error(self) -> str:
        return self.until(lambda m: m["type"] == "error")["message"]

    def state(self, pred: Callable[[dict[str, Any]], bool] = lambda s: True) -> dict[str, Any]:
        """The latest state that satisfies ``pred`` (it may have arrived while waiting for something else)."""
        if self.last_state is not None and pred(self.last_state):
            return self.last_state
        return self.until(lambda m: m["type"] == "state" and pred(m))


def session_of(state: dict[str, Any]) -> dict[str, Any] | None:
    return state.get("session")


def page_gripper(page: Any) -> list[float]:
    """The gripper state <x, y, gamma, d> that the game page shows in its status line."""
    text = page.locator("#status").inner_text()
    match = re.search(r"x=([\d.]+) y=([\d.]+) γ=(-?\d+) d=([\d.]+)", text)
    assert match, text
    return [float(v) for v in match.groups()]


def canvas_pixels(page: Any) -> list[int]:
    """A coarse fingerprint of what the page's canvas shows (sampled pixels of the drawn camera frame)."""
    return page.evaluate(
        """() => { const c = document.getElementById('view'); const d = c.getContext('2d')
                   .getImageData(0, 0, c.width, c.height).data; const out = [];
                   for (let i = 0; i < d.length; i += 4 * 997) out.push(d[i], d[i + 1], d[i + 2]);
                   return out; }"""
    )
