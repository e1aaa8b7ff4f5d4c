"""Fixtures of the game tests: the real simulated cell, a recording game and a FastAPI test client."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urljoin

import pytest
from fastapi.testclient import TestClient

from lerobot_dough.teleoperators.dough_game.backend import SimCellBackend
from lerobot_dough.teleoperators.dough_game.play import PlayConfig, build_game
from lerobot_dough.teleoperators.dough_game.server import create_app

REPO_ID = "test/dough_game"
#: Debian's Chromium (``make browser``); Playwright drives it, nothing is downloaded.
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium driven by Playwright, shared by a module's browser tests."""
    from playwright.sync_api import sync_playwright

    from lerobot_dough.teleoperators.dough_game.browser import CHROMIUM_ARGS

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


class LoopbackClient(TestClient):
    """A TestClient that reaches the app as a browser on this machine does, with Host ``127.0.0.1``.

    (Starlette's default host name, ``testserver``, is refused by the game's DNS-rebinding guard.)
    """

    def __init__(self, app: Any, **kwargs: Any) -> None:
        super().__init__(app, base_url="http://127.0.0.1", **kwargs)

    def websocket_connect(self, url: str, *args: Any, **kwargs: Any) -> Any:
        return super().websocket_connect(urljoin("ws://127.0.0.1", url), *args, **kwargs)


@pytest.fixture
def play_config(tmp_path: Path) -> PlayConfig:
    return PlayConfig(repo_id=REPO_ID, root=tmp_path / "dataset", db_path=tmp_path / "game.sqlite", port=0)


@pytest.fixture
def make_client(play_config: PlayConfig) -> Iterator[Callable[..., tuple[TestClient, Any, Any]]]:
    """Build (client, game, recorder) for the simulated cell; everything is closed at the end of the test."""
    opened: list[tuple[TestClient, Any]] = []

    def make(
        backend: Any = None, proposer: Any = None, cfg: PlayConfig | None = None, token: str | None = None
    ):
        cfg = cfg or play_config
        if token is not None:
            cfg.token = token
        game, recorder = build_game(cfg, backend=backend or SimCellBackend(seed=0), proposer=proposer)
        client = LoopbackClient(create_app(game, cfg))
        client.__enter__()
        opened.append((client, recorder))
        return client, game, recorder

    yield make
    for client, recorder in reversed(opened):
        client.__exit__(None, None, None)
        if recorder is not None:
            recorder.close()
