"""How the console process serves: uvicorn's server, kept from killing the process on a signal (the console still
has to release its shared memory), and the viser operator page when the settings ask for one."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING

import uvicorn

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

    api_url = f"http://{settings.host}:{settings.port}" if settings.port else None
    page = ConsolePage(port, host=settings.host, port_num=settings.viser_port, api_url=api_url, teach=teach)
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
