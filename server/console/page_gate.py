"""The operator page behind a token when it is served through the console's port (TLS: ``server.console.relay``).

A browser cannot put a token into an ``Authorization`` header of a page load or of a WebSocket, so the page gets
a session instead: ``PageGate`` (ASGI middleware) answers every request outside the API (``/api/...``, ``/docs``,
``/openapi.json``) that carries no valid session cookie with a small login form (401), and refuses such a
WebSocket before its handshake (403). The form posts the token to ``LOGIN_PATH`` (in the body, never in a URL);
the token is checked like any other (``server.console.access``: the viewer's or the operator's; a wrong one is
counted per address and in ``/events``, 429 past the limit), and a right one gets a random session id in an
``HttpOnly; SameSite=Strict`` cookie (``Secure`` over https) and a redirect to the page. Sessions live in memory
for ``SESSION_S`` (a restarted console asks again) and are bounded in number. The page itself then works as
before: every write still needs the operator token typed into it, so a viewer's session sees everything and
changes nothing.
"""

from __future__ import annotations

import html
import secrets
import threading
import time
from http.cookies import SimpleCookie
from urllib.parse import parse_qs

from starlette.types import ASGIApp, Receive, Scope, Send

from server.console.access import Access, Role
from server.errors import PortError

SESSION_COOKIE = "wpconsole_session"
LOGIN_PATH = "/login"
#: How long a page session lasts [s].
SESSION_S = 12 * 3600.0
MAX_SESSIONS = 1000
#: Paths the gate leaves alone: the API has its own checks (``server.console.routes.deps``).
API_PREFIXES = ("/api/", "/docs", "/openapi.json", "/redoc")

_FORM = """<!doctype html><html><head><meta charset="utf-8"><title>WorkPartner console</title>
<style>body{{font:16px sans-serif;margin:4em auto;max-width:26em}}input,button{{font-size:1em;padding:.3em}}
.err{{color:#c92a2a}}</style></head><body><h1>WorkPartner console</h1>
<p>Reading this console needs its viewer or operator token (printed by <code>wpconsole serve</code>).</p>
<p class="err">{error}</p>
<form method="post" action="{action}"><input type="password" name="token" autocomplete="current-password"
 autofocus required> <button type="submit">Open the page</button></form></body></html>"""


class PageSessions:
    """Session ids -> (role, expiry [s, monotonic]); thread-safe, bounded (the oldest dropped first)."""

    def __init__(self, lifetime_s: float = SESSION_S, max_sessions: int = MAX_SESSIONS) -> None:
        self.lifetime_s, self.max_sessions = lifetime_s, max_sessions
        self._by_id: dict[str, tuple[Role, float]] = {}
        self._mutex = threading.Lock()

    def open(self, role: Role) -> str:
        sid = secrets.token_urlsafe(32)
        with self._mutex:
            if len(self._by_id) >= self.max_sessions:
                del self._by_id[next(iter(self._by_id))]
            self._by_id[sid] = (role, time.monotonic() + self.lifetime_s)
        return sid

    def role(self, sid: str | None) -> Role | None:
        if not sid:
            return None
        with self._mutex:
            entry = self._by_id.get(sid)
            if entry is None or entry[1] < time.monotonic():
                self._by_id.pop(sid, None)
                return None
            return entry[0]


def _header(scope: Scope, name: bytes) -> str:
    return next((v.decode("latin-1") for k, v in scope.get("headers", []) if k.lower() == name), "")


def _session_id(scope: Scope) -> str | None:
    cookie = SimpleCookie()
    try:
        cookie.load(_header(scope, b"cookie"))
    except Exception:  # a malformed cookie header: no session
        return None
    morsel = cookie.get(SESSION_COOKIE)
    return None if morsel is None else morsel.value


async def _answer(send: Send, status: int, body: str, headers: list[tuple[bytes, bytes]] | None = None) -> None:
    data = body.encode()
    base = [(b"content-type", b"text/html; charset=utf-8"), (b"content-length", str(len(data)).encode())]
    base.append((b"cache-control", b"no-store"))
    await send({"type": "http.response.start", "status": status, "headers": base + (headers or [])})
    await send({"type": "http.response.body", "body": data})


class PageGate:
    """A session cookie for everything outside the API while ``access.reads_need_token`` (module doc)."""

    def __init__(self, app: ASGIApp, access: Access, sessions: PageSessions | None = None) -> None:
        self.app = app
        self.access = access
        self.sessions = sessions or PageSessions()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if (
            scope["type"] not in ("http", "websocket")
            or not self.access.reads_need_token
            or path.startswith(API_PREFIXES)
            or self.sessions.role(_session_id(scope)) is not None
        ):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "log in to the page first"})
            return
        if path == LOGIN_PATH and scope.get("method") == "POST":
            await self._login(scope, receive, send)
            return
        await _answer(send, 401, _FORM.format(error="", action=LOGIN_PATH))

    async def _login(self, scope: Scope, receive: Receive, send: Send) -> None:
        body = b""
        while True:  # BodyLimit, outside this gate, caps the size
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body", False):
                break
        token = parse_qs(body.decode("utf-8", "replace")).get("token", [""])[0]
        client = scope.get("client")
        address = str(client[0]) if client else "unknown"
        try:
            role = self.access.role(token, address, "page login")
        except PortError as exc:
            extra = [(k.lower().encode(), v.encode()) for k, v in getattr(exc, "headers", {}).items()]
            error = html.escape(str(exc.args[0]) if exc.args else "refused")
            await _answer(send, exc.status, _FORM.format(error=error, action=LOGIN_PATH), extra)
            return
        if role is None:
            await _answer(send, 401, _FORM.format(error="type the token", action=LOGIN_PATH))
            return
        self.access.audit.lock("page_login", role, address=address)
        cookie = f"{SESSION_COOKIE}={self.sessions.open(role)}; Path=/; HttpOnly; SameSite=Strict"
        cookie += "; Secure" if scope.get("scheme") == "https" else ""
        headers = [(b"location", b"/"), (b"set-cookie", cookie.encode())]
        await _answer(send, 303, "", headers)
