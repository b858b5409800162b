"""What the page needs from the server: read snapshots, take the control lock, send commands, record.

``web`` never touches the arm. It talks to the server exactly like a REST client does, through this
port, which the server's hub implements (the same checks as REST: token, lease, validation). The page
declares here everything it uses and nothing more; it never reaches past the port.

Refusals: a call the server refuses raises ``RequestRefused`` (``str(exc)`` is the reason);
``LeaseRefused`` means the caller does not hold the control lock (any more). A command the control loop
refuses arrives later, as the exception of the future ``send`` returns.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from controller.commands import Command, FixturesConfig
from controller.kinematics import ArmModel
from controller.types import ControlStatus, Snapshot
from hardware.world import SimWorld


class RequestRefused(Exception):
    """The server refused a request of the page; ``args[0]`` is the reason."""


class LeaseRefused(RequestRefused):
    """The caller does not hold the control lock (never had it, released, expired or taken over)."""


@dataclass(frozen=True)
class RecordingRun:
    """A recording running on the console (started from any front end): id, name, started [s since the epoch],
    samples written, its file's size so far [bytes]."""

    id: str
    name: str
    started_s: float
    samples: int
    size_bytes: int


class ConsolePort(Protocol):
    """Implemented by the server. Token: the operator token; lease: from ``acquire``."""

    @property
    def backend(self) -> str: ...

    @property
    def simulated(self) -> bool:
        """Whether simulated-world commands (payload, push, hand spring, wall) are available."""
        ...

    @property
    def arm(self) -> ArmModel: ...

    @property
    def force_limit_n(self) -> float:
        """The controller's force limit [N] (scales the force arrow)."""
        ...

    def latest(self) -> Snapshot | None:
        """The newest snapshot, or None before the first tick."""
        ...

    def world(self) -> SimWorld | None:
        """The simulated world as last set through the server (any front end), None without one."""
        ...

    def control_status(self) -> ControlStatus: ...

    def fixtures(self) -> FixturesConfig:
        """The virtual fixtures in force (drawn in the 3D view)."""
        ...

    def fixture_names(self) -> tuple[str, ...]:
        """The name of each keep-out plane of ``fixtures()``, in the same order."""
        ...

    def set_fixtures(
        self, token: str | None, lease: str | None, config: FixturesConfig, names: tuple[str, ...]
    ) -> None:
        """Replace the fixtures as ``PUT /api/fixtures`` does (token and lease checked; the loop applies them, then
        they are persisted and served). Blocks until the loop answered; RequestRefused with its reason."""
        ...

    def recordings_running(self) -> tuple[RecordingRun, ...]:
        """The recordings running now (from any front end)."""
        ...

    def page_resynced(self, client: str, silent_s: float, closed: bool) -> None:
        """Browser ``client`` had taken in nothing for ``silent_s`` [s]: closed so that it reconnects with the whole
        page (``closed``; its socket did not drain), or sent no plots until it caught up (its script was behind).
        Counted (``GET /api/health``) and logged."""
        ...

    def acquire(self, token: str | None, owner: str, force: bool = False) -> str:
        """Take the control lock for ``owner``; returns a lease. RequestRefused / LeaseRefused."""
        ...

    def release(self, token: str | None, lease: str) -> None:
        """Give the lock back (holds the arm). Unknown or stale lease: LeaseRefused."""
        ...

    def renew(self, token: str | None, lease: str | None) -> None:
        """Refresh the lease's inactivity timer; LeaseRefused when it no longer holds the lock."""
        ...

    def send(self, token: str | None, lease: str | None, command: Command) -> Future[None]:
        """Check token and lease (RequestRefused / LeaseRefused, changing nothing), then queue ``command``
        for the control loop. The future resolves once the loop applied it; its exception, when the loop
        refused it, carries the reason in ``args[0]``. Also refreshes the lease's activity timer."""
        ...

    def start_recording(self, token: str | None, lease: str | None, name: str) -> str:
        """Start a recording (lease checked); returns its id."""
        ...

    def stop_recording(self, token: str | None, lease: str | None, rec_id: str) -> Path | None:
        """Stop recording ``rec_id`` (lease checked); the path of its MCAP file (None when unknown)."""
        ...
