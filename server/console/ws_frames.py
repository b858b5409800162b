"""What a client may send on ``/api/ws``, checked before anything acts on it: a malformed frame gets a reply naming
what is wrong (status 422) and the socket stays open. Frames are JSON text objects: ``{"ack": seq}`` (a credit), or a
command ``{"id": any, "cmd": str, "token": str, "lease": str, "body": object}`` (``server.console.ws``)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect

#: The fields of a command frame that must be text when present (null counts as absent).
TEXT_FIELDS = ("cmd", "token", "lease")


def error_reply(detail: str, msg_id: Any = None) -> dict[str, Any]:
    return {"type": "reply", "id": msg_id, "status": 422, "detail": detail}


def command_problem(msg: dict[str, Any]) -> str | None:
    """What is wrong with a command frame's fields (their names and types), None when nothing is."""
    for name in TEXT_FIELDS:
        value = msg.get(name)
        if value is not None and not isinstance(value, str):
            return f"{name} must be a string, got {type(value).__name__}"
    if not isinstance(msg.get("cmd"), str):
        return "cmd must be a string"
    body = msg.get("body")
    if body is not None and not isinstance(body, dict):
        return f"body must be an object, got {type(body).__name__}"
    return None


async def receive_message(ws: WebSocket) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The next frame as a JSON object, or the error reply for it (a binary frame, not JSON, not an object, neither
    a command nor an ack); WebSocketDisconnect when the client left."""
    frame = await ws.receive()
    if frame["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(frame.get("code", 1000), frame.get("reason"))
    text = frame.get("text")
    if text is None:
        return None, error_reply("binary frames are not taken: send each message as JSON text")
    try:
        msg = json.loads(text)
    except ValueError:
        return None, error_reply("not JSON")
    if not isinstance(msg, dict):
        return None, error_reply(f"a message must be a JSON object, got {type(msg).__name__}")
    if "cmd" not in msg and "ack" not in msg:
        return None, error_reply("a message needs cmd (a command) or ack (a credit)", msg.get("id"))
    return msg, None
