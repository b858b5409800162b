"""HTTP hygiene on every response of the console's port, and the client's address for the audit trail.

``Hygiene`` (ASGI middleware, around the whole app): every HTTP response carries ``X-Content-Type-Options:
nosniff`` (a browser never runs a JSON answer or a recording as a script or a page) and ``Referrer-Policy:
no-referrer``; an HTML response (the operator page when it is served through this port, FastAPI's ``/docs``)
also ``Content-Security-Policy: PAGE_CSP`` and ``X-Frame-Options: DENY``. ``extra`` adds headers to every response
(TLS adds ``Strict-Transport-Security`` this way). CORS: none, so a page of another origin cannot read the API
(the browser's same-origin rule), unless ``cors_origins`` names origins: then Starlette's ``CORSMiddleware``
answers their preflights and only theirs (``CORS_OPTIONS``; ``server.console.app``).

``PAGE_CSP`` is what viser's client needs and no more: its one self-contained ``index.html`` unpacks its own
script (inline, then evaluated: ``'unsafe-inline' 'unsafe-eval'``), compiles WebAssembly (``'wasm-unsafe-eval'``),
makes workers and images from ``blob:`` and ``data:`` URLs and talks to its own origin (``connect-src 'self'``:
its WebSocket on the same host and port; CSP 3 browsers count ``ws``/``wss`` of the same origin as ``'self'``).
Nothing from another origin loads, nothing may frame the page, forms post only here (the page's login,
``server.console.page_gate``), no plug-ins.

``ClientAddress`` sets ``server.console.audit.CLIENT_ADDRESS`` to the peer's address for the request (HTTP and
WebSocket alike), so every ``/events`` entry written while it is handled carries it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.console.audit import CLIENT_ADDRESS

PAGE_CSP = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:",
        "worker-src 'self' blob:",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self' data:",
        "connect-src 'self' blob: data:",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    )
)
#: On every HTTP response.
ALWAYS = ((b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"))
#: On every HTML response, beside ``ALWAYS``.
ON_HTML = ((b"content-security-policy", PAGE_CSP.encode()), (b"x-frame-options", b"DENY"))


class Hygiene:
    """Adds ``ALWAYS`` (and on HTML ``ON_HTML``) and ``extra`` to every HTTP response (module doc)."""

    def __init__(self, app: ASGIApp, extra: Mapping[str, str] | None = None) -> None:
        self.app = app
        self.extra = tuple((k.lower().encode(), v.encode()) for k, v in (extra or {}).items())

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                have = {k.lower() for k, _ in headers}
                html = any(k.lower() == b"content-type" and v.startswith(b"text/html") for k, v in headers)
                added = (*ALWAYS, *(ON_HTML if html else ()), *self.extra)
                message["headers"] = headers + [(k, v) for k, v in added if k not in have]
            await send(message)

        await self.app(scope, receive, send_with_headers)


#: ``CORSMiddleware``'s options beside ``allow_origins`` (``cors_origins``): the API's methods and headers.
CORS_OPTIONS: dict[str, Any] = {
    "allow_methods": ["GET", "POST", "PUT", "DELETE"],
    "allow_headers": ["Authorization", "Content-Type", "X-Control-Lease"],
    "max_age": 600,
}


class ClientAddress:
    """Sets ``CLIENT_ADDRESS`` to the peer of the connection while the request is handled (module doc)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        client = scope.get("client")
        if scope["type"] not in ("http", "websocket") or not client:
            await self.app(scope, receive, send)
            return
        reset = CLIENT_ADDRESS.set(str(client[0]))
        try:
            await self.app(scope, receive, send)
        finally:
            CLIENT_ADDRESS.reset(reset)
