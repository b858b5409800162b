"""The operator token and the control lock (one owner at a time, a lease with an inactivity timeout).

Token: compared in constant time (``hmac.compare_digest``); None -> ``Unauthorized`` (401), wrong ->
``WrongToken`` (401). Lock: ``acquire`` returns a lease id; every state-changing call must present the
current holder's lease (``LockConflict``, 409, naming the holder, otherwise). A lease not used for
``timeout_s`` expires (the hub then holds the arm). Thread-safe: a short lock guards the lease record,
never held across I/O or the loop.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from controller.types import ControlStatus
from server.errors import LockConflict, Unauthorized, WrongToken


def generate_token() -> str:
    """A fresh random token, the operator's or the viewer's (URL-safe, 32 bytes of entropy)."""
    return secrets.token_urlsafe(32)


def bearer_token(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header value, None when absent or not Bearer."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        return None
    return value.strip()


class TokenCheck:
    """Checks a token (the operator's; the viewer's in ``server.console.access``) in constant time."""

    def __init__(self, token: str) -> None:
        if len(token) < 8:
            raise ValueError("token must be at least 8 characters")
        self._token = token.encode()

    def matches(self, token: str) -> bool:
        """Whether ``token`` is this one (constant time)."""
        return hmac.compare_digest(token.encode(), self._token)

    def check(self, token: str | None) -> None:
        if token is None or token == "":
            raise Unauthorized("missing operator token: send Authorization: Bearer <token>")
        if not hmac.compare_digest(token.encode(), self._token):
            raise WrongToken("wrong operator token")


@dataclass(frozen=True)
class Lease:
    id: str
    owner: str
    since_s: float


class ControlLock:
    """One owner at a time. clock: monotonic seconds; timeout_s: inactivity before a lease expires."""

    def __init__(self, timeout_s: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.clock = clock
        self._mutex = threading.Lock()
        self._lease: Lease | None = None
        self._last_active_s = 0.0

    def status(self) -> ControlStatus:
        lease = self._lease
        return ControlStatus(held=lease is not None, owner=None if lease is None else lease.owner)

    def acquire(self, owner: str, force: bool = False) -> tuple[Lease, Lease | None]:
        """(new lease, the lease it displaced when forced); LockConflict when held and not forced."""
        with self._mutex:
            now = self.clock()
            held = self._lease
            if held is not None and not force:
                raise LockConflict(
                    f"control lock held by {held.owner!r} since {now - held.since_s:.1f} s; "
                    'send {"force": true} to take it over'
                )
            lease = Lease(secrets.token_urlsafe(16), owner, now)
            self._lease, self._last_active_s = lease, now
            return lease, held

    def check(self, lease: str | None, refresh: bool = True) -> Lease:
        """The current lease when ``lease`` is it (refreshing its timer), LockConflict otherwise."""
        with self._mutex:
            held = self._lease
            if held is None:
                raise LockConflict("control lock not held: POST /api/control/acquire first")
            if lease is None or not hmac.compare_digest(lease.encode(), held.id.encode()):
                raise LockConflict(f"control lock held by {held.owner!r}: send its lease in X-Control-Lease")
            if refresh:
                self._last_active_s = self.clock()
            return held

    def release(self, lease: str | None) -> Lease:
        """Give the lock back; LockConflict when ``lease`` is not the holder's."""
        held = self.check(lease, refresh=False)
        with self._mutex:
            if self._lease is held:
                self._lease = None
        return held

    def expire(self) -> Lease | None:
        """Drop the lease if it was inactive for ``timeout_s``; returns the expired lease (or None)."""
        with self._mutex:
            held = self._lease
            if held is not None and self.clock() - self._last_active_s > self.timeout_s:
                self._lease = None
                return held
            return None
