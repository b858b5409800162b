"""The operator page through the console's own port: viser's client build and its WebSocket, relayed.

viser 1.1 serves plain HTTP and WebSocket only. With TLS on, the console serves viser's client (one
self-contained ``index.html`` in the viser package, ``CLIENT_INDEX``) at ``/`` and relays the WebSocket the
client opens on the page's own URL (``wss://host:port/``, subprotocol ``viser-v<version>``) to viser on
loopback (``ws://127.0.0.1:<viser_port>/``), message for message in both directions, holding at most
``RELAY_QUEUE`` messages for a browser that does not read. So a browser trusts one
certificate and one origin: the page, ``/api/...`` and ``/api/ws`` on one HTTPS port.

``add_page_relay(app, viser_port)`` adds both routes to the console's app.
"""

from __future__ import annotations

import asyncio
import contextlib
import gzip
import logging
from functools import cache
from pathlib import Path

import viser
import websockets
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route, WebSocketRoute
from starlette.types import ASGIApp
from starlette.websockets import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import ClientConnection, connect

log = logging.getLogger("wpconsole.relay")

#: viser's client build: the page viser itself serves at ``/``.
CLIENT_INDEX = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
#: The largest message relayed from viser (its own server's limit) [bytes].
MAX_MESSAGE_BYTES = 50 * 1024 * 1024
#: Messages from viser the relay holds while the browser's socket does not drain. Small, so that a stalled browser
#: stalls the relay's reading too: viser's pings then go unanswered and its delivery watch (``web.delivery``)
#: sees the stall, as without the relay (the relay answers pings only when it reads).
RELAY_QUEUE = 4


@cache
def _client_build() -> tuple[bytes, bytes]:
    """viser's index.html, plain and gzipped (read and compressed once)."""
    raw = CLIENT_INDEX.read_bytes()
    return raw, gzip.compress(raw, compresslevel=6)


async def page(request: Request) -> Response:
    """``GET /``: viser's client (gzipped when the browser accepts it)."""
    raw, packed = _client_build()
    headers = {"Cache-Control": "no-cache", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        return Response(packed, media_type="text/html; charset=utf-8", headers=headers)
    return Response(raw, media_type="text/html; charset=utf-8", headers=headers)


async def _browser_to_viser(ws: WebSocket, upstream: ClientConnection) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        data = msg.get("bytes")
        await upstream.send(data if data is not None else msg.get("text", ""))


async def _viser_to_browser(ws: WebSocket, upstream: ClientConnection) -> None:
    async for data in upstream:
        if isinstance(data, bytes):
            await ws.send_bytes(data)
        else:
            await ws.send_text(data)


def relay_endpoint(viser_port: int) -> object:
    """The WebSocket endpoint relaying one page to viser on ``127.0.0.1:viser_port``."""
    url = f"ws://127.0.0.1:{viser_port}/"

    async def relay(ws: WebSocket) -> None:
        offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")]
        try:
            upstream = await connect(
                url, subprotocols=offered or None, max_size=MAX_MESSAGE_BYTES, max_queue=RELAY_QUEUE,  # type: ignore[arg-type]
                compression=None, ping_interval=None,
            )  # fmt: skip
        except (OSError, websockets.InvalidHandshake) as exc:
            log.warning("page relay: viser on %s unreachable: %s", url, exc)
            await ws.close(code=1011)
            return
        async with upstream:
            await ws.accept(subprotocol=upstream.subprotocol)
            tasks = [asyncio.create_task(f(ws, upstream)) for f in (_browser_to_viser, _viser_to_browser)]
            try:
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in tasks:
                    t.cancel()
                for t in tasks:
                    with contextlib.suppress(
                        asyncio.CancelledError, WebSocketDisconnect, websockets.ConnectionClosed, RuntimeError
                    ):
                        await t
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await ws.close()

    return relay


def add_page_relay(app: ASGIApp, viser_port: int) -> None:
    """Serve the page at ``/`` and relay its WebSocket at ``/`` to viser on loopback (FastAPI/Starlette ``app``)."""
    router = app.router  # type: ignore[attr-defined]
    router.routes.append(Route("/", page, methods=["GET"]))
    router.routes.append(WebSocketRoute("/", relay_endpoint(viser_port)))  # type: ignore[arg-type]
