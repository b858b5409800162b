"""What keeps the console's event loop free whoever calls it: a cap on request bodies and on telemetry viewers.

``BodyLimit`` (ASGI middleware, outermost after Starlette's error handler): a request whose ``Content-Length``
is over ``max_bytes`` is answered 413 at once, before the body is read, before the token is checked and before
anything is parsed (the server reads no more than the length says); a body without a length (chunked) is read
as it streams in, up to the cap, before anything else, and answered 413 as soon as it passes it (nginx's
``client_max_body_size`` does the same). Without the
cap a 30 MB body was read and parsed as JSON on the event loop, long enough for the control process to miss the
console's heartbeat and stop the arm.

``ViewerLimit`` (ASGI middleware): at most ``max_viewers`` telemetry WebSockets (``/api/ws``) at once; one beyond
is refused with HTTP 503 before the handshake completes, before routing: a flood of viewers costs the event loop
little more than their sockets.
"""

from __future__ import annotations

import asyncio
import json
from collections import deque
from typing import ClassVar

from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from server.settings import MAX_BODY_BYTES, MAX_VIEWERS


def too_large(max_bytes: int) -> str:
    """The 413's detail."""
    return f"the request body is over {max_bytes} bytes (max_body_bytes)"


class BodyLimit:
    """413 for a request body over ``max_bytes`` (module doc)."""

    def __init__(self, app: ASGIApp, max_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        length = headers.get(b"content-length")
        if length is not None:
            if not length.isdigit() or int(length) > self.max_bytes:
                await _answer_413(send, self.max_bytes)
                return
            await self.app(scope, receive, send)  # the server reads no more than the length said
            return
        if b"transfer-encoding" not in headers:
            await self.app(scope, receive, send)
            return
        body = await self._streamed(receive)  # a body without a length: read up to the cap before anything else
        if body is None:
            await _answer_413(send, self.max_bytes)
            return
        await self.app(scope, _replay(body, receive), send)

    async def _streamed(self, receive: Receive) -> list[Message] | None:
        """The body's messages, None once they pass ``max_bytes``."""
        messages: list[Message] = []
        received = 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                return messages
            received += len(message.get("body", b""))
            if received > self.max_bytes:
                return None
            if not message.get("more_body", False):
                return messages


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """``receive`` that gives ``messages`` first, then what the server has (a disconnect)."""
    waiting = list(messages)

    async def replayed() -> Message:
        return waiting.pop(0) if waiting else await receive()

    return replayed


async def _answer_413(send: Send, max_bytes: int) -> None:
    body = json.dumps({"detail": too_large(max_bytes)}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": 413, "headers": [*headers, (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


class ViewerLimit:
    """At most ``max_viewers`` sockets on ``path`` at once, 503 beyond (module doc; the event loop's thread only)."""

    def __init__(self, app: ASGIApp, max_viewers: int = MAX_VIEWERS, path: str = "/api/ws") -> None:
        self.app = app
        self.max_viewers = max_viewers
        self.path = path
        #: Sockets served now.
        self.viewers = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "websocket" or scope["path"] != self.path:
            await self.app(scope, receive, send)
            return
        if self.viewers >= self.max_viewers:
            await _refuse_viewer(scope, send, f"{self.max_viewers} viewers are connected (max_viewers): try later")
            return
        self.viewers += 1
        try:
            await self.app(scope, receive, send)
        finally:
            self.viewers -= 1


async def _refuse_viewer(scope: Scope, send: Send, detail: str) -> None:
    """HTTP 503 instead of the handshake (the WebSocket denial response), or close 1013 (try again later)."""
    if "websocket.http.response" not in scope.get("extensions", {}):
        await send({"type": "websocket.close", "code": 1013, "reason": detail[:120]})
        return
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "websocket.http.response.start", "status": 503, "headers": headers})
    await send({"type": "websocket.http.response.body", "body": body})


#: New WebSocket handshakes taken per turn of the event loop (each costs ~1-3 ms: parsing, routing, the app).
HANDSHAKES_PER_TURN = 4


class AdmittedHandshakes(WebSocketsSansIOProtocol):
    """uvicorn's WebSocket protocol, but a flood of new sockets is taken ``HANDSHAKES_PER_TURN`` per turn of the event
    loop: 200 viewers connecting at once were 0.6 s of handshakes in one turn, the heartbeat's timer waiting behind
    them. Everything a socket receives before its handshake is taken is kept, in order."""

    _waiting: ClassVar[deque[AdmittedHandshakes]] = deque()
    _scheduled: ClassVar[bool] = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        self._admitted = False
        self._early: list[bytes] = []

    def data_received(self, data: bytes) -> None:
        if self._admitted:
            super().data_received(data)
            return
        self._early.append(data)
        if len(self._early) == 1:
            cls = AdmittedHandshakes
            cls._waiting.append(self)
            if not cls._scheduled:
                cls._scheduled = True
                self.loop.call_soon(cls._admit)

    @classmethod
    def _admit(cls) -> None:
        loop = asyncio.get_running_loop()
        for _ in range(min(HANDSHAKES_PER_TURN, len(cls._waiting))):
            proto = cls._waiting.popleft()
            proto._admitted = True
            if proto.transport.is_closing():
                continue
            for data in proto._early:
                proto.data_received(data)
            proto._early = []
        if cls._waiting:
            loop.call_soon(cls._admit)  # the next turn: timers and other I/O first
        else:
            cls._scheduled = False
