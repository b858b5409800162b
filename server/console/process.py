"""The console process: REST, WebSocket and the viser page over the control process's shared memory.

Started by the supervisor as ``python -m server.console INSTANCE [--standby]``, with the settings in
``WPCONSOLE_CHILD_SETTINGS`` and the operator token in ``WPCONSOLE_TOKEN``. The hub (token and lease
checks, one path for REST, WebSocket and the page) talks to the loop through ``IpcLink`` and to the
recordings through ``RecorderClient``. The heartbeat comes from uvicorn's event loop (``ConsoleRuntime.serving``
beats every ``BEAT_PERIOD_S``): a hung web server stops it and the control process stops the arm.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any

from controller.kinematics import ArmModel
from hardware.backends import description_by_name
from server.console.control_client import IpcLink
from server.console.hub import Hub
from server.console.live.start import LiveServers, LiveUnavailable, start_live
from server.console.recorder_client import RecorderClient
from server.console.seams import ControlProcessStatus
from server.console.teach_service import TeachService, teach_service
from server.lifecycle import child_settings, die_with_parent
from server.settings import Settings, control_rate_hz, controller_config, controller_model

log = logging.getLogger("wpconsole.console")

BEAT_PERIOD_S = 0.05


@dataclass
class ConsoleRuntime:
    """What the app serves in the console process (``server.console.routes.deps.Served``)."""

    settings: Settings
    hub: Hub
    link: IpcLink
    recordings: RecorderClient
    teach: TeachService
    live: LiveServers | None = None

    def process_status(self) -> ControlProcessStatus:
        return self.link.status()

    def serving(self) -> Coroutine[Any, Any, None]:
        return self._heartbeat()

    async def _heartbeat(self) -> None:
        """Runs on uvicorn's event loop: while it runs, the link heartbeats to the control process."""
        while True:
            self.link.beat()
            await asyncio.sleep(BEAT_PERIOD_S)

    def shutdown(self) -> None:
        if self.live is not None:
            self.live.stop()
        self.hub.stop()
        self.link.close()


def build_console(instance: str, settings: Settings, token: str, model: ArmModel) -> ConsoleRuntime:
    """The hub over the control process and the recorder of ``instance`` (the lease watcher not started)."""
    link = IpcLink(
        instance,
        backend=settings.backend,
        rate_hz=control_rate_hz(settings),
        force_limit_n=controller_config(settings).force_limit_n,
    )
    link.start()
    recordings = RecorderClient(instance, settings.recordings_dir)
    hub = Hub(
        link,
        model,
        token=token,
        recordings=recordings,
        force_source=settings.force_source,
        lease_timeout_s=settings.lease_timeout_s,
        read_requires_token=settings.read_requires_token,
        settings_dir=settings.settings_path(),
    )
    recordings.log("/events", {"event": "console_started", "pid": os.getpid()})
    return ConsoleRuntime(settings, hub, link, recordings, teach_service(hub, settings))


def run(instance: str, standby: bool = False) -> int:
    """Serve until SIGTERM. ``standby``: import and build everything that does not touch the ports or the
    shared memory, then wait for ``go`` on stdin (the supervisor promotes a standby when the console it
    replaces is gone: a restart then costs no imports)."""
    from server.console.app import create_app
    from server.console.serving import ConsoleServer, console_config, start_page
    from server.console.ws import BoundedWebSocketProtocol

    settings = child_settings()
    model = controller_model(settings, description_by_name(settings.arm))
    if settings.viser:
        import web.console  # noqa: F401 - imported ahead, for a fast start when promoted
    if settings.foxglove:
        import server.console.live.foxglove
    if settings.zenoh:
        import server.console.live.zenoh  # noqa: F401 - the same
    if standby and sys.stdin.readline().strip() != "go":
        return 0  # the supervisor is gone or shutting down
    runtime = build_console(instance, settings, os.environ["WPCONSOLE_TOKEN"], model)
    runtime.hub.start()
    page = None
    try:
        try:
            runtime.live = start_live(runtime.hub, settings)  # the supervisor checked the ports at its start
        except LiveUnavailable as exc:  # a promoted console: REST, the page and STOP matter more
            log.error("%s: serving without the live publishers", exc)
        page = start_page(runtime.hub, runtime.teach, settings)
        app = create_app(runtime)
        config = console_config(
            app,
            settings,
            log_level="warning",
            lifespan="on",
            ws=BoundedWebSocketProtocol,
            ws_per_message_deflate=False,  # per-message zlib: a fifth of the event loop's time with 50 viewers
        )
        ConsoleServer(config).run()
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if page is not None:
            page.stop()
        runtime.shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m server.console")
    parser.add_argument("instance")
    parser.add_argument("--standby", action="store_true", help="wait for 'go' on stdin before serving")
    args = parser.parse_args(argv)
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(args.instance, args.standby)
