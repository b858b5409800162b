"""The console process: REST, WebSocket and the viser page over the control process's shared memory.

Started by the supervisor as ``python -m server.console INSTANCE``, with the settings in
``WPCONSOLE_CHILD_SETTINGS`` and the operator token in ``WPCONSOLE_TOKEN``. The hub (token and lease
checks, one path for REST, WebSocket and the page) talks to the loop through ``IpcLink`` and to the
recordings through ``RecorderClient``. The heartbeat comes from uvicorn's event loop (``ConsoleRuntime.beat``
every ``BEAT_PERIOD_S``): a hung web server stops it and the control process stops the arm.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
from dataclasses import dataclass
from typing import Any

from controller.kinematics import ArmModel
from hardware.backends import description_by_name
from hardware.description import ArmDescription
from server.control import ControlProcessStatus
from server.control.build import control_rate_hz
from server.control.process import child_settings, die_with_parent
from server.hub import Hub
from server.ipc.link import IpcLink
from server.recorder_service import RecorderClient
from server.settings import Settings

log = logging.getLogger("wpconsole.console")

BEAT_PERIOD_S = 0.05


@dataclass
class _Described:
    description: ArmDescription


@dataclass
class ConsoleRuntime:
    """What the app serves in the console process (the same names as ``server.runtime.Runtime``)."""

    settings: Settings
    token: str
    arm: _Described
    model: ArmModel
    loop: IpcLink
    hub: Hub
    recordings: RecorderClient
    started: bool = True

    def process_status(self) -> ControlProcessStatus:
        return self.loop.status()

    async def heartbeat(self) -> None:
        """Runs on uvicorn's event loop: while it runs, the link heartbeats to the control process."""
        while True:
            self.loop.beat()
            await asyncio.sleep(BEAT_PERIOD_S)

    def shutdown(self) -> None:
        self.hub.stop()
        self.loop.close()


class _IpcWorld:
    """The simulated world behind the link: world commands go to the control process like any other."""

    def __init__(self, link: IpcLink) -> None:
        self._link = link

    def set_world(self, cmd: Any) -> None:
        self._link.submit(cmd)

    @property
    def world(self) -> Any:
        return self._link.world()


def build_console(instance: str, settings: Settings, token: str) -> ConsoleRuntime:
    description = description_by_name(settings.arm)
    link = IpcLink(instance, backend=settings.backend, rate_hz=control_rate_hz(settings))
    link.start()
    recordings = RecorderClient(instance, settings.recordings_dir)
    model = ArmModel.from_description(description)
    hub = Hub(
        link,  # type: ignore[arg-type]
        model,
        token=token,
        world=_IpcWorld(link) if settings.backend in ("sim", "can-sim", "ideal") else None,
        recordings=recordings,  # type: ignore[arg-type]
        lease_timeout_s=settings.lease_timeout_s,
        read_requires_token=settings.read_requires_token,
    )
    recordings.log("/events", {"event": "console_started", "pid": os.getpid()})
    return ConsoleRuntime(settings, token, _Described(description), model, link, hub, recordings)


def run(instance: str) -> int:
    import uvicorn

    from server.app import create_app
    from server.serve import console_server, start_page

    settings = child_settings()
    runtime = build_console(instance, settings, os.environ["WPCONSOLE_TOKEN"])
    runtime.hub.start()
    page = start_page(runtime.hub, settings)
    try:
        app = create_app(runtime)  # type: ignore[arg-type]
        config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning", lifespan="on")
        console_server(config).run()
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if page is not None:
            page.stop()
        runtime.shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m server.console INSTANCE", file=sys.stderr)
        return 2
    return run(args[0])


if __name__ == "__main__":
    sys.exit(main())
