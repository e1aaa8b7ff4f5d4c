"""DNS-rebinding protection of the game server without a token: only loopback Host names are served.

A page on any site can make its own host name resolve to 127.0.0.1 (DNS rebinding) and then talk to the game
as a same-origin page: its Origin and Host headers agree, so an Origin check alone lets it drive the robot.
The Host header still carries the attacker's name, though, so a server that only answers to ``localhost``,
``127.0.0.1``, ``[::1]`` (any port) refuses it, as Jupyter and similar local servers do. With a token every
request must present it (:class:`~lerobot_dough.teleoperators.dough_game.server.TokenGuard`) and any Host
name is fine.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from lerobot_dough.teleoperators.dough_game.config import is_loopback


def loopback_host(host_header: str | None) -> bool:
    """True for a Host header naming this machine by a loopback name or address, with or without a port."""
    if not host_header:
        return False
    try:
        name = urlsplit(f"//{host_header}").hostname  # lower-cased, IPv6 brackets removed
    except ValueError:
        return False
    return name is not None and is_loopback(name)


class LoopbackHostGuard:
    """ASGI middleware: HTTP requests and WebSockets whose Host is not a loopback name are refused."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.state = getattr(app, "state", None)  # the wrapped FastAPI app's state (its GameHub)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        if loopback_host(headers.get("host")):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 4403, "reason": "unknown host name"})
            return
        response = JSONResponse(
            {
                "detail": "this game only answers to http://127.0.0.1, http://localhost or http://[::1]; "
                "start it with --token=<secret> to serve other host names"
            },
            status_code=403,
        )
        await response(scope, receive, send)
