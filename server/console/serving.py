"""How the console process serves: uvicorn's server, kept from killing the process on a signal (the console still
has to release its shared memory), over TLS when the settings carry a certificate (``console_config``: TLS 1.2
the lowest version, ``Strict-Transport-Security`` on every response, the page relayed through the console's port:
``server.console.relay``), and the viser operator page when the settings ask for one."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import uvicorn
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.console.tls_policy import page_host
from server.settings import Settings
from web.port import ConsolePort
from web.teach_port import TeachPort

if TYPE_CHECKING:
    from web.console import ConsolePage


def start_page(port: ConsolePort, teach: TeachPort, settings: Settings) -> ConsolePage | None:
    """The viser page over ``port`` (the hub) and ``teach`` when the settings ask for one, else None."""
    if not settings.viser:
        return None
    from web.console import ConsolePage

    scheme = "https" if settings.tls else "http"
    api_url = f"{scheme}://{settings.host}:{settings.port}" if settings.port else None
    page = ConsolePage(port, host=page_host(settings), port_num=settings.viser_port, api_url=api_url, teach=teach)
    page.start()
    return page


class ConsoleServer(uvicorn.Server):
    """uvicorn's server, but a SIGTERM/SIGINT is not re-raised after its graceful stop: the console still has to
    release its shared memory (uvicorn would kill the process first)."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        original = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)


#: ``Strict-Transport-Security`` with TLS on: browsers keep to https for this host for a year.
HSTS = (b"strict-transport-security", b"max-age=31536000")


class StrictTransport:
    """ASGI middleware adding ``HSTS`` to every HTTP response (around the whole app, outermost)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_hsts(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), HSTS]
            await send(message)

        await self.app(scope, receive, send_with_hsts)


def console_config(app: Any, settings: Settings, **options: Any) -> uvicorn.Config:
    """uvicorn's configuration for ``app`` on the settings' host and port; with a certificate, over TLS (1.2 the
    lowest version), HSTS on every response and the page (when served) relayed through this port."""
    if not settings.tls:
        return uvicorn.Config(app, host=settings.host, port=settings.port, **options)
    from server.console.tls import MIN_TLS_VERSION

    assert settings.tls_cert is not None and settings.tls_key is not None, "serve resolves the certificate first"
    if settings.viser:
        from server.console.relay import add_page_relay

        add_page_relay(app, settings.viser_port)
    config = uvicorn.Config(
        StrictTransport(app), host=settings.host, port=settings.port, ssl_certfile=settings.tls_cert,
        ssl_keyfile=settings.tls_key, **options,
    )  # fmt: skip
    config.load()
    assert config.ssl is not None
    config.ssl.minimum_version = MIN_TLS_VERSION
    return config
