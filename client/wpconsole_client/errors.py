"""What the console answers when it does not do what was asked, as exceptions with the console's own words.

Every error of this client is a ``ConsoleError``; none is a bare ``httpx`` or ``websockets`` error.

| exception | cause |
| --- | --- |
| ``Refused`` | 409: the control loop refused in its present state (its reason), or the lock is held by another |
| ``LeaseLost`` | the control lock was lost inside ``console.control()`` (taken by force, expired, a console restart) |
| ``Unauthorized`` | 401 (no or a wrong token) or 403 (the viewer token's write) |
| ``Invalid`` | 422: a value the console does not accept; ``field`` names it (``"stiffness_n_per_m.0"``) |
| ``NotFound`` | 404: unknown id, or not on this backend (simulated-world calls on the real arm) |
| ``TooLarge`` | 413: beyond what the loop can hold (a taught path longer than the replay buffer) |
| ``ConsoleUnreachable`` | no console answers at ``url`` (refused connection, time-out, a restart that did not end) |
| ``WaitTimeout`` | ``wait_until`` / ``settle`` ran out of time; ``last`` is the last state seen |
| ``ProtocolMismatch`` | an answer lacks a field this client needs (client and console versions differ) |
"""

from __future__ import annotations

from typing import Any


class ConsoleError(Exception):
    """Base of every error of this client. ``status``: the HTTP status (None without an answer);
    ``detail``: the console's words; ``method`` and ``path``: the request."""

    def __init__(self, detail: str, *, status: int | None = None, method: str = "", path: str = "") -> None:
        where = f"{method} {path}: " if method else ""
        code = f"HTTP {status}: " if status is not None else ""
        super().__init__(f"{where}{code}{detail}")
        self.detail, self.status, self.method, self.path = detail, status, method, path


class Refused(ConsoleError):
    """409: the loop's reason (e.g. ``enable refused: the arm is stopped; reset first``) or the lock's holder."""


class LeaseLost(Refused):
    """The control lock this script held is gone: raised at the next call after the keep-alive saw it."""


class Unauthorized(ConsoleError):
    """401: no operator token or a wrong one; 403: a token that may not do this (the viewer's write)."""


class Invalid(ConsoleError):
    """422: ``field`` is the value refused (dotted path inside the body, None when the console names none)."""

    def __init__(self, detail: str, *, field: str | None = None, **kw: Any) -> None:
        super().__init__(detail, **kw)
        self.field = field


class NotFound(ConsoleError):
    """404: no such id, or not served on this backend."""


class TooLarge(ConsoleError):
    """413: more than the loop can hold."""


class ConsoleUnreachable(ConsoleError):
    """No console answers at ``url``."""

    def __init__(self, url: str, reason: str) -> None:
        super().__init__(f"no console answers at {url}: {reason}")
        self.url = url


class WaitTimeout(ConsoleError, TimeoutError):
    """``wait_until`` / ``settle`` did not see its condition in ``timeout_s``; ``last``: the last state seen."""

    def __init__(self, detail: str, last: Any = None) -> None:
        super().__init__(detail)
        self.last = last


class ProtocolMismatch(ConsoleError):
    """An answer the client cannot read: a missing field or a value of another type."""


_BY_STATUS: dict[int, type[ConsoleError]] = {
    401: Unauthorized,
    403: Unauthorized,
    404: NotFound,
    409: Refused,
    413: TooLarge,
    422: Invalid,
}

#: How the console's lock check words a request whose lease is not the holder's (``server`` auth).
LOCK_WORDS = "control lock"


def _field_of(loc: Any) -> str | None:
    """``["body", "gains", 0]`` -> ``"gains.0"`` (FastAPI's location, less where it was: body, query, path)."""
    if not isinstance(loc, list | tuple) or not loc:
        return None
    parts = [str(p) for p in loc]
    if parts[0] in ("body", "query", "path", "header") and len(parts) > 1:
        parts = parts[1:]
    return ".".join(parts)


def _words(detail: Any) -> tuple[str, str | None]:
    """The console's detail as text, and the field it names (FastAPI's list of errors, or a string)."""
    if isinstance(detail, list) and detail and isinstance(detail[0], dict):
        first = detail[0]
        field = _field_of(first.get("loc"))
        msg = str(first.get("msg", "invalid"))
        text = "; ".join(f"{_field_of(e.get('loc')) or '?'}: {e.get('msg', '')}" for e in detail if isinstance(e, dict))
        return (text or msg), field
    return str(detail), None


def error_for(status: int, body: Any, *, method: str, path: str, holding_lease: bool) -> ConsoleError:
    """The exception for an answer with ``status`` >= 400 and JSON ``body`` (``{"detail": ...}``)."""
    detail = body.get("detail", body) if isinstance(body, dict) else body
    text, field = _words(detail)
    cls = _BY_STATUS.get(status, ConsoleError)
    if cls is Refused and holding_lease and text.startswith(LOCK_WORDS):
        cls = LeaseLost
    if cls is Invalid:
        return Invalid(text, field=field, status=status, method=method, path=path)
    return cls(text, status=status, method=method, path=path)
