"""Messages between the browser and the game server, validated with pydantic.

Every text frame from the browser must parse into exactly one of the client messages below; anything else
(bad JSON, unknown type, extra keys, NaN, out-of-range coordinates) is rejected with an error message shown to
the player and never reaches the robot.
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

#: Largest text frame accepted from a browser; real messages are well under 200 bytes.
MAX_MESSAGE_BYTES = 2048
#: Longest player name.
MAX_NAME_LENGTH = 32

Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False, strict=True)]
Gamma = Literal[-1, 0, 1]
PlayerName = Annotated[str, Field(min_length=1, max_length=MAX_NAME_LENGTH, pattern=r"^[\w .\-']+$")]


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Start(_Message):
    """Take control and start a session in one mode."""

    type: Literal["start"]
    name: PlayerName
    mode: Literal["game", "free", "correction"] = "game"


class Click(_Message):
    """A click on the image: the absolute action <x, y, gamma, d> (thesis 4.1.1)."""

    type: Literal["click"]
    x: Unit
    y: Unit
    gamma: Gamma
    d: Unit

    @property
    def action(self) -> dict[str, float]:
        """The click as an action dict; the game checks it with ``lerobot_dough.actions.as_action``."""
        return {"x": self.x, "y": self.y, "gamma": self.gamma, "d": self.d}


class Accept(_Message):
    """Correction mode: execute the policy's proposed action unchanged."""

    type: Literal["accept"]


class Next(_Message):
    """Bank the running score and move on to the next goal."""

    type: Literal["next"]


class Stop(_Message):
    """End the session early (its episodes are kept) and release control."""

    type: Literal["stop"]


class Ping(_Message):
    """Round-trip probe; answered with a ``pong`` carrying ``t`` back."""

    type: Literal["ping"]
    t: Annotated[float, Field(allow_inf_nan=False)] = 0.0


ClientMessage = Annotated[Start | Click | Accept | Next | Stop | Ping, Field(discriminator="type")]
_ADAPTER: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)


class ProtocolError(ValueError):
    """A browser message that is not acceptable; the text is shown to the player."""


def parse_client_message(text: str | bytes) -> Start | Click | Accept | Next | Stop | Ping:
    """Parse and validate one browser message, raising ``ProtocolError`` with a readable reason."""
    if isinstance(text, bytes):
        raise ProtocolError("binary messages are not accepted; send JSON text")
    if len(text.encode("utf-8", errors="replace")) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message too long (more than {MAX_MESSAGE_BYTES} bytes)")
    try:
        payload = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"message is not valid JSON: {exc.msg}") from None
    if not isinstance(payload, dict) or "type" not in payload:
        raise ProtocolError("message must be a JSON object with a 'type'")
    try:
        return _ADAPTER.validate_python(payload)
    except ValidationError as exc:
        problems = "; ".join(_describe(err) for err in exc.errors())
        raise ProtocolError(f"invalid {payload.get('type')!r} message: {problems}") from None


def _describe(err: dict) -> str:
    # loc is (tag, field, ...) for a tagged union; a bad tag has no field part.
    loc = [str(part) for part in err.get("loc", ())[1:]]
    return f"{'.'.join(loc)}: {err['msg']}" if loc else str(err["msg"])
