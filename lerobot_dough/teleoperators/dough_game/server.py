"""The game's web app: FastAPI pages + one WebSocket per browser (binary JPEG frames out, JSON commands in).

Only one browser controls the robot at a time; the others watch. Every command runs on one worker thread, so
robot calls never overlap and the asyncio loop keeps streaming frames while the robot moves. With a token
every HTTP request and WebSocket must carry it (see :class:`TokenGuard`); without one only loopback Host names
are served (see :mod:`~lerobot_dough.teleoperators.dough_game.host_guard`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from http.cookies import SimpleCookie
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from lerobot_dough.teleoperators.dough_game.config import ServerSettings
from lerobot_dough.teleoperators.dough_game.game import GameController, GameError
from lerobot_dough.teleoperators.dough_game.host_guard import LoopbackHostGuard
from lerobot_dough.teleoperators.dough_game.protocol import (
    Accept,
    Click,
    Next,
    Ping,
    ProtocolError,
    Start,
    Stop,
    parse_client_message,
)
from lerobot_dough.teleoperators.dough_game.questionnaire import (
    SurveyError,
    questionnaire_json,
    validate_answers,
)

logger = logging.getLogger(__name__)

STATIC_DIR = Path(str(resources.files("lerobot_dough.teleoperators.dough_game") / "static"))
TOKEN_COOKIE = "dough_token"
#: How often a lost cell is probed again.
RECOVERY_PERIOD_S = 2.0


class TokenGuard:
    """ASGI middleware: every HTTP request and WebSocket must present the token.

    Accepted from the ``token`` query parameter, an ``Authorization: Bearer`` / ``X-Dough-Token`` header or the
    cookie that a request with a valid query token sets (so that the page's own assets and its WebSocket
    need no token in their URLs).
    """

    def __init__(self, app: ASGIApp, token: str):
        self.app = app
        self.token = token

    def _presented(self, scope: Scope) -> tuple[str | None, bool]:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return query["token"][0], True
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip(), False
        if "x-dough-token" in headers:
            return headers["x-dough-token"], False
        cookie = SimpleCookie()
        with contextlib.suppress(Exception):
            cookie.load(headers.get("cookie", ""))
        if TOKEN_COOKIE in cookie:
            return cookie[TOKEN_COOKIE].value, False
        return None, False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        presented, from_query = self._presented(scope)
        ok = presented is not None and secrets.compare_digest(presented.encode(), self.token.encode())
        if not ok:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 4401, "reason": "token required"})
                return
            response = JSONResponse(
                {"detail": "a valid token is required: open the page as /?token=<token>"}, status_code=401
            )
            await response(scope, receive, send)
            return
        if scope["type"] == "http" and from_query:

            async def send_with_cookie(message: Message) -> None:
                if message["type"] == "http.response.start":
                    value = f"{TOKEN_COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
                    message.setdefault("headers", []).append((b"set-cookie", value.encode("latin-1")))
                await send(message)

            await self.app(scope, receive, send_with_cookie)
            return
        await self.app(scope, receive, send)


class _Client:
    def __init__(self, ws: WebSocket, cid: int):
        self.ws = ws
        self.id = cid
        self.wake = asyncio.Event()
        self.send_lock = asyncio.Lock()
        self.frame_version = -1
        self.state_key: tuple[int, bool, bool] | None = None
        self.frames_sent = 0
        #: The robot command this browser started, while it runs (its socket keeps being read meanwhile).
        self.command: asyncio.Task | None = None

    async def send_json(self, payload: dict[str, Any]) -> None:
        async with self.send_lock:
            await self.ws.send_text(json.dumps(payload))

    async def send_bytes(self, data: bytes) -> None:
        async with self.send_lock:
            await self.ws.send_bytes(data)


class GameHub:
    """The connected browsers, who controls the robot, and the background loops (frames, score, recovery)."""

    def __init__(self, game: GameController, settings: ServerSettings):
        self.game = game
        self.settings = settings
        self.clients: dict[int, _Client] = {}
        self.controller_id: int | None = None
        self._next_id = 0
        # One worker: robot/simulator/recorder calls never run concurrently.
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dough-game")
        self._tasks: list[asyncio.Task] = []
        self._command_running = False

    async def run_in_worker(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self.executor, lambda: fn(*args, **kwargs))

    def notify(self) -> None:
        for client in self.clients.values():
            client.wake.set()

    # --- lifecycle -----------------------------------------------------------------------------------------
    async def startup(self) -> None:
        await self.run_in_worker(self.game.connect)
        self._tasks = [
            asyncio.create_task(self._score_loop(), name="score"),
            asyncio.create_task(self._camera_loop(), name="camera"),
            asyncio.create_task(self._recovery_loop(), name="recovery"),
        ]

    async def shutdown(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await self.run_in_worker(self.game.stop)
        self.executor.shutdown(wait=True)

    async def _score_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.score_period_s)
            if not self.game.busy:
                with contextlib.suppress(Exception):
                    await self.run_in_worker(self.game.refresh_score)
            self.notify()

    async def _camera_loop(self) -> None:
        if not self.game.backend.live:
            return
        period = 1.0 / self.settings.fps
        while True:
            t0 = time.monotonic()
            if not self._command_running and await self.run_in_worker(self.game.poll_frame):
                self.notify()
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))

    async def _recovery_loop(self) -> None:
        while True:
            await asyncio.sleep(RECOVERY_PERIOD_S)
            if self.game.outage is not None and not self._command_running:
                await self.run_in_worker(self.game.try_recover)
                self.notify()

    # --- clients -------------------------------------------------------------------------------------------
    def role(self, client: _Client) -> str:
        return "player" if self.controller_id == client.id else "watcher"

    async def _pump(self, client: _Client) -> None:
        """Send new frames (at most ``fps`` per second) and state changes to one browser."""
        period = 1.0 / self.settings.fps
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(client.wake.wait(), timeout=1.0)
            client.wake.clear()
            key = (self.game.state_version, self.controller_id == client.id, self._command_running)
            if key != client.state_key:
                client.state_key = key
                await client.send_json(self.view(client))
            frame = self.game.frame_jpeg(self.settings.jpeg_quality)
            if frame is not None and frame[0] != client.frame_version:
                client.frame_version = frame[0]
                await client.send_bytes(frame[1])
                client.frames_sent += 1
                await asyncio.sleep(period)

    def view(self, client: _Client) -> dict[str, Any]:
        view = self.game.snapshot()
        # Busy until the hub takes the next command: a click sent while this shows is refused as stale.
        view["busy"] = bool(view["busy"] or self._command_running)
        view["role"] = self.role(client)
        view["controlled"] = self.controller_id is not None
        view["watchers"] = len(self.clients) - (1 if self.controller_id is not None else 0)
        return view

    async def serve(self, ws: WebSocket) -> None:
        self._next_id += 1
        client = _Client(ws, self._next_id)
        self.clients[client.id] = client
        pump = asyncio.create_task(self._pump(client))
        client.wake.set()
        try:
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                text = message.get("text")
                raw: str | bytes = text if text is not None else message.get("bytes") or b""
                await self._handle(client, raw)
        except WebSocketDisconnect:
            pass
        finally:
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump
            if client.command is not None:  # let the robot finish the motion before the episode is committed
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await asyncio.shield(client.command)
            self.clients.pop(client.id, None)
            if self.controller_id == client.id:
                # The player left: commit their data and free the robot for the next player.
                self.controller_id = None
                # Shielded: a server that cancels this handler as the socket goes (TestClient, an ASGI
                # server shutting down) must not drop the queued commit of the player's episode.
                commit = asyncio.ensure_future(self.run_in_worker(self.game.stop))
                try:
                    await asyncio.shield(commit)
                except asyncio.CancelledError:
                    self.notify()
                    raise
                except Exception:
                    logger.exception("committing the episode of a leaving player failed")
            self.notify()

    async def _error(self, client: _Client, text: str) -> None:
        await client.send_json({"type": "error", "message": text})

    async def _handle(self, client: _Client, raw: str | bytes) -> None:
        try:
            msg = parse_client_message(raw)
        except ProtocolError as exc:
            await self._error(client, str(exc))
            return
        if isinstance(msg, Ping):
            await client.send_json({"type": "pong", "t": msg.t})
            return
        if isinstance(msg, Start):
            if self.controller_id not in (None, client.id):
                player = self.game.session.player if self.game.session else "another player"
                await self._error(client, f"{player} is playing right now; you can watch until they finish")
                return
            self.controller_id = client.id
        elif self.controller_id != client.id:
            await self._error(client, "only the controlling player can command the robot; you are watching")
            return
        if self._command_running:
            # Sent from an image that no longer shows the scene (the robot is moving): never executed later.
            await self._error(client, "the robot is still moving; wait for the new image")
            return
        self._command_running = True
        self.notify()
        # The command runs beside this socket's reader, so that clicks arriving meanwhile are refused above
        # instead of queueing up behind it (1000 queued clicks would all run, each on a stale image).
        client.command = asyncio.create_task(self._execute(client, msg))

    async def _execute(self, client: _Client, msg: Any) -> None:
        try:
            if isinstance(msg, Start):
                await self.run_in_worker(self.game.start, msg.name, msg.mode)
                if self.game.session is None and self.game.outage is None:
                    self.controller_id = None
            elif isinstance(msg, Click):
                await self.run_in_worker(self.game.click, msg.action)
            elif isinstance(msg, Accept):
                await self.run_in_worker(self.game.accept)
            elif isinstance(msg, Next):
                await self.run_in_worker(self.game.next_goal)
                s = self.game.session
                if s is not None and s.finished:
                    await client.send_json(
                        {
                            "type": "game_over",
                            "total_score": s.total_score,
                            "rank": s.rank,
                            "player": s.player,
                        }
                    )
            elif isinstance(msg, Stop):
                await self.run_in_worker(self.game.stop)
                self.controller_id = None
        except (GameError, ValueError) as exc:
            await self._send_error_quietly(client, str(exc))
        except Exception as exc:  # never let one command kill the connection
            logger.exception("command %s failed", type(msg).__name__)
            await self._send_error_quietly(client, f"internal error: {exc}")
        finally:
            self._command_running = False
            client.command = None
            self.notify()

    async def _send_error_quietly(self, client: _Client, text: str) -> None:
        with contextlib.suppress(Exception):  # the browser may have left while the command ran
            await self._error(client, text)


def create_app(game: GameController, settings: ServerSettings) -> FastAPI:
    """The FastAPI app of one game (the pages, the JSON API and the WebSocket)."""
    settings.validate()
    hub = GameHub(game, settings)

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        await hub.startup()
        try:
            yield
        finally:
            await hub.shutdown()

    app = FastAPI(
        title="lerobot-dough game", lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None
    )
    app.state.hub = hub
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/survey", include_in_schema=False)
    def survey_page() -> FileResponse:
        return FileResponse(STATIC_DIR / "survey.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    def state() -> dict[str, Any]:
        view = game.snapshot()
        view["busy"] = bool(view["busy"] or hub._command_running)
        view["controlled"] = hub.controller_id is not None
        return view

    @app.get("/api/leaderboard")
    def leaderboard(limit: int = 10, mode: str = "game") -> dict[str, Any]:
        if not 1 <= limit <= 100:
            raise HTTPException(422, "limit must be in [1, 100]")
        return {"entries": [e.__dict__ for e in game.store.leaderboard(limit, mode)]}

    @app.get("/api/questionnaire")
    def questionnaire() -> dict[str, Any]:
        return questionnaire_json()

    @app.post("/api/survey")
    async def submit_survey(request: Request) -> dict[str, Any]:
        body = await request.body()
        if len(body) > 16_384:
            raise HTTPException(413, "survey submission too large")
        try:
            payload = json.loads(body)
        except json.JSONDecodeError:
            raise HTTPException(422, "survey submission must be JSON") from None
        if not isinstance(payload, dict) or not isinstance(payload.get("answers"), dict):
            raise HTTPException(422, "survey submission must be {'answers': {...}, 'player': optional name}")
        player = payload.get("player")
        if player is not None and (not isinstance(player, str) or not 0 < len(player) <= 32):
            raise HTTPException(422, "player must be a name of 1-32 characters")
        try:
            answers = validate_answers(payload["answers"])
        except SurveyError as exc:
            raise HTTPException(422, str(exc)) from None
        rid = await asyncio.to_thread(game.store.add_survey_response, answers, player)
        return {"ok": True, "id": rid}

    @app.websocket("/ws")
    async def websocket(ws: WebSocket) -> None:
        origin = ws.headers.get("origin")
        host = ws.headers.get("host")
        if origin and host and urlsplit(origin).netloc != host:
            # A page from another site must not drive the robot through the player's browser.
            await ws.close(code=4403, reason="cross-origin WebSocket refused")
            return
        await ws.accept()
        await hub.serve(ws)

    if settings.token:
        return TokenGuard(app, settings.token)  # type: ignore[return-value]
    return LoopbackHostGuard(app)  # type: ignore[return-value]


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


class GameServer:
    """Runs the app with uvicorn in a background thread (``lerobot-dough play``, the teleoperator, tests)."""

    def __init__(self, game: GameController, settings: ServerSettings):
        import uvicorn

        settings.validate()
        self.settings = settings
        self.port = settings.port or free_port(settings.host)
        self.app = create_app(game, settings)
        config = uvicorn.Config(
            self.app,
            host=settings.host,
            port=self.port,
            log_level="warning",
            lifespan="on",
            ws="websockets-sansio",
        )
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.settings.host}]" if ":" in self.settings.host else self.settings.host
        return f"http://{host}:{self.port}/"

    def start(self, timeout_s: float = 30.0) -> GameServer:
        self._thread = threading.Thread(target=self._server.run, name="dough-game-server", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the game server did not start on {self.settings.host}:{self.port}")
            time.sleep(0.02)
        logger.info("game running at %s", self.url)
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=30)
            self._thread = None

    def __enter__(self) -> GameServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
