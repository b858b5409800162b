"""What the server hands the web page: read snapshots, take the control lock, send commands.

``web`` never touches the arm. It talks to the server exactly like a REST client does, through this
port, which ``server`` implements (the same checks as REST: token, lease, validation). Errors carry
the HTTP status a REST client would get, so every front end reports them the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from controller.kinematics import ArmModel
from controller.types import ArmAction, ControlRequest, Snapshot
from hardware.sim.world import WorldCommand


class PortError(Exception):
    """A refused request; ``status`` is the HTTP status REST answers with, ``args[0]`` the reason."""

    status: int = 400


class Unauthorized(PortError):
    """No token (401)."""

    status = 401


class Forbidden(PortError):
    """Wrong token (403)."""

    status = 403


class LockConflict(PortError):
    """The control lock is held by someone else, or not acquired (409); the message names the holder."""

    status = 409


class NotAvailable(PortError):
    """Not on this backend (404), e.g. simulated-world commands on the real arm."""

    status = 404


class Refused(PortError):
    """The loop refused the request in its current state (409), e.g. enable while faulted."""

    status = 409


@dataclass(frozen=True)
class ArmCommand:
    """enable, disable, stop (latched), reset (clears faults and the stop latch, never enables)."""

    action: ArmAction


Command = ControlRequest | ArmCommand | WorldCommand


@dataclass(frozen=True)
class ControlStatus:
    """Who holds the control lock: held, owner (a display name) and since when [s, monotonic]."""

    held: bool
    owner: str | None = None


class ConsolePort(Protocol):
    """Implemented by the server. Token: the operator token; lease: from ``acquire``."""

    @property
    def backend(self) -> str: ...

    @property
    def simulated(self) -> bool: ...

    @property
    def arm(self) -> ArmModel: ...

    def latest(self) -> Snapshot | None:
        """The newest snapshot, or None before the first tick."""
        ...

    def control_status(self) -> ControlStatus: ...

    def acquire(self, token: str | None, owner: str, force: bool = False) -> str:
        """Take the control lock for ``owner``; returns a lease. Unauthorized/Forbidden/LockConflict."""
        ...

    def release(self, token: str | None, lease: str) -> None:
        """Give the lock back (holds the arm). Unknown or stale lease: LockConflict."""
        ...

    def send(self, token: str | None, lease: str | None, command: Command) -> None:
        """Check token and lease, then queue the command for the loop (or apply it to the sim world).

        Also refreshes the lease's activity timer. Raises a PortError subclass, changing nothing.
        """
        ...
