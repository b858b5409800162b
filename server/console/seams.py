"""The seams between the console (hub, REST, WebSocket, page) and what runs the arm and the recordings.

``ControlLink``: all the hub and the app use of the control loop. ``server.control.loop.ControlLoop`` implements it
in-process (tests, demos, ``server.inprocess``); a client of a control process implements it over
IPC. Every command goes through ``submit`` (controller requests, arm actions and simulated-world values);
the loop answers each one through the future: a result of None once applied, or ``CommandRefused`` with
its reason.

``RecordingStore``: all the hub and the app use of the recordings (``server.recorder.writer.Recordings``
in-process, or a client of a recorder process). Its values are frozen ``RecordingInfo``.
"""

from __future__ import annotations

from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from controller.collision_values import CollisionSetting
from controller.commands import (
    ArmCommand,
    Command,
    CommandRefused,
    FixturesConfig,
    PayloadConfig,
    ReplayChunk,
    ReplayStart,
    ReplayStop,
    SensorRebias,
    StabilitySetting,
)
from controller.types import ControlRequest, Snapshot
from hardware.world import SimWorld
from server.errors import PortError, Refused
from server.formats.recording import RecordingInfo
from web.port import RecordingRun

#: The commands for the loop itself; the rest (``hardware.world.WorldCommand``) are simulated-world values.
LOOP_COMMANDS = (
    ControlRequest,
    ArmCommand,
    PayloadConfig,
    SensorRebias,
    FixturesConfig,
    StabilitySetting,
    CollisionSetting,
    ReplayChunk,
    ReplayStart,
    ReplayStop,
)


@dataclass(frozen=True)
class ControlProcessStatus:
    """What the console knows of the process that runs the loop: its pid, whether it ticks, its last tick."""

    pid: int | None
    alive: bool
    ticks: int


class ControlLink(Protocol):
    """The control loop as the console sees it."""

    @property
    def backend(self) -> str:
        """The backend's name (``hardware.backends.BACKENDS``)."""
        ...

    @property
    def rate_hz(self) -> float:
        """The configured control rate [Hz]."""
        ...

    @property
    def simulated(self) -> bool:
        """Whether the loop applies simulated-world commands (it refuses them otherwise)."""
        ...

    @property
    def force_limit_n(self) -> float:
        """The controller's force limit [N]."""
        ...

    def latest(self) -> Snapshot | None:
        """The newest snapshot (immutable), or None before the first tick. Never blocks."""
        ...

    def world_state(self) -> SimWorld | None:
        """The simulated world as the loop last applied it (None without one). Never blocks."""
        ...

    def submit(self, command: Command) -> Future[None]:
        """Queue ``command`` for the loop (never blocks); the future resolves after the tick that applied
        it, or raises ``controller.commands.CommandRefused`` with the loop's reason."""
        ...

    def wait_tick(self, after: int, timeout_s: float) -> Snapshot | None:
        """Block until a snapshot with tick > ``after`` exists (or the timeout); returns the latest."""
        ...


class RecordingStore(Protocol):
    """The recordings as the console sees them. Thread-safe."""

    def start(self, name: str | None = None) -> RecordingInfo:
        """Start one (ValueError on a bad name, ``server.errors.Refused`` when too many run)."""
        ...

    def stop(self, rec_id: str) -> RecordingInfo | None:
        """Stop ``rec_id`` after writing every snapshot published so far; None when unknown."""
        ...

    def get(self, rec_id: str) -> RecordingInfo | None: ...

    def list(self) -> list[RecordingInfo]: ...

    def log(self, topic: str, message: dict[str, Any]) -> None:
        """Send a /command or /events message to every running recording."""
        ...

    def mcap_path(self, rec_id: str) -> Path | None:
        """The MCAP file of ``rec_id`` (finished or growing), None when unknown."""
        ...

    def csv_path(self, rec_id: str) -> Path | None:
        """The /state channel of a finished recording as CSV, None when unknown or still running."""
        ...

    def stop_all(self) -> None: ...


#: How long a REST call waits for the loop to apply a command [s].
APPLY_TIMEOUT_S = 2.0


def wait_applied(fut: Future[None], timeout_s: float = APPLY_TIMEOUT_S) -> None:
    """Wait for the loop to apply a command; ``Refused`` (409) with the loop's reason when it did not."""
    try:
        fut.result(timeout=timeout_s)
    except FutureTimeout:
        raise Refused("the control loop did not apply the command in time") from None
    except PortError:
        raise
    except CommandRefused as exc:
        raise Refused(str(exc.args[0]) if exc.args else "refused by the control loop") from None
    except Exception as exc:  # an arm refusal the loop did not wrap
        raise Refused(str(exc)) from exc


def running_recordings(store: RecordingStore) -> tuple[RecordingRun, ...]:
    """The running recordings of ``store``, with the size of their file so far (0 before it exists)."""
    runs = []
    for r in store.list():
        if r.running:
            path = store.mcap_path(r.id)
            size = path.stat().st_size if path is not None and path.exists() else 0
            runs.append(RecordingRun(r.id, r.name, r.started_s, r.samples, size))
    return tuple(runs)
