"""The refusals of the server's front ends, with the HTTP status REST answers (WebSocket replies carry it too).

Each subclasses ``web.port.RequestRefused`` (and ``LockConflict`` also ``web.port.LeaseRefused``), so the
page catches them without knowing HTTP. The loop refuses with ``controller.commands.CommandRefused``; the hub
turns that into ``Refused`` (409) with the loop's reason.
"""

from __future__ import annotations

from web.port import LeaseRefused, RequestRefused


class PortError(RequestRefused):
    """A refused request; ``status`` is the HTTP status REST answers with, ``args[0]`` the reason."""

    status: int = 400


class Unauthorized(PortError):
    """No token (401)."""

    status = 401


class WrongToken(Unauthorized):
    """A token that is not this console's (401: not authenticated; counted per address by the console)."""


class Forbidden(PortError):
    """Authenticated but not allowed (403), e.g. a write with the viewer token."""

    status = 403


class LockConflict(PortError, LeaseRefused):
    """The control lock is held by someone else, or not acquired (409); the message names the holder."""

    status = 409


class NotAvailable(PortError):
    """Not on this backend (404), e.g. simulated-world commands on the real arm."""

    status = 404


class Refused(PortError):
    """The loop refused the request in its current state (409), e.g. enable while faulted."""

    status = 409


class Unprocessable(PortError):
    """Well-formed but cannot be carried out (422), e.g. a taught path the arm cannot reach."""

    status = 422


class TooLarge(PortError):
    """Beyond a size the loop can hold (413), e.g. a taught path longer than the replay buffer."""

    status = 413


class InsufficientStorage(PortError):
    """What the request changes could not be persisted (507): the disk is full or refused the write; nothing
    was applied. The message names the directory and the error."""

    status = 507


def storage_error(what: str, exc: OSError) -> InsufficientStorage:
    """``InsufficientStorage`` naming ``what`` could not be saved, the directory (``exc.filename``) and the error."""
    where = f" in {exc.filename}" if exc.filename else ""
    return InsufficientStorage(f"{what} could not be saved{where}: {exc.strerror or exc}; nothing was changed")
