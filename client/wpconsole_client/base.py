"""What ``Console`` and ``AsyncConsole`` share: where the console is, the token, the lease, and how an answer
becomes a value or an exception (``errors.py``)."""

from __future__ import annotations

import os
from typing import Any, TypeVar

from wpconsole_client.api import Call
from wpconsole_client.errors import ConsoleUnreachable, LeaseLost, ProtocolMismatch, error_for
from wpconsole_client.lease import RENEW_FRACTION, LeaseKeeper
from wpconsole_client.stream import _Core
from wpconsole_client.types import Lease

T = TypeVar("T")
#: Where a console is when no URL is given (``WPCONSOLE_URL`` overrides).
DEFAULT_URL = "http://127.0.0.1:8000"
#: How long one request may take [s]: commands wait for the loop to apply them.
REQUEST_TIMEOUT_S = 15.0


class ConsoleBase:
    """``url`` (default ``$WPCONSOLE_URL`` or ``DEFAULT_URL``), ``token`` (default ``$WPCONSOLE_TOKEN``): the
    operator token, needed for every write. Reading needs none unless the console says ``read_requires_token``."""

    def __init__(self, url: str | None = None, token: str | None = None) -> None:
        self.url = (url or os.environ.get("WPCONSOLE_URL") or DEFAULT_URL).rstrip("/")
        if "://" not in self.url:
            raise ValueError(f"url must be like http://host:port, got {self.url!r}")
        self.token = token if token is not None else os.environ.get("WPCONSOLE_TOKEN") or None
        self._lease: Lease | None = None
        self._keeper: LeaseKeeper | None = None

    @property
    def lease(self) -> Lease | None:
        """The control lock's lease while inside ``control()``, else None."""
        return self._lease

    @property
    def keeper(self) -> LeaseKeeper | None:
        """The thread keeping the lease inside ``control()`` (``keeper.lost`` is an Event), else None."""
        return self._keeper

    def _auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def _headers(self) -> dict[str, str]:
        h = self._auth()
        if self._lease is not None:
            h["X-Control-Lease"] = self._lease.lease
        return h

    def _check(self, call: Call[Any] | None = None) -> None:
        """LeaseLost when the lease of this ``control()`` block is gone (STOP still goes out)."""
        keeper = self._keeper
        if keeper is not None and keeper.lost.is_set() and not (call is not None and call.despite_lost_lease):
            raise LeaseLost(f"the control lock was lost: {keeper.reason}")

    def _unreachable(self, exc: Exception) -> ConsoleUnreachable:
        return ConsoleUnreachable(self.url, f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)

    def _answer(self, call: Call[T], status: int, body: Any) -> T:
        """The value of an answer, or the exception for it (a LeaseLost also marks the keeper)."""
        if status >= 400:
            err = error_for(status, body, method=call.method, path=call.path, holding_lease=self._lease is not None)
            if isinstance(err, LeaseLost) and self._keeper is not None:
                self._keeper.mark_lost(err.detail)
            raise err
        return call.decode(body)

    def _body(self, call: Call[Any], status: int, read: Any) -> Any:
        """``read()`` (the answer's JSON); an answer that is not JSON is the detail of an error or a mismatch."""
        try:
            return read()
        except ValueError:
            if status >= 400:
                return {"detail": f"HTTP {status} without JSON"}
            raise ProtocolMismatch(f"{call.method} {call.path}: the answer is not JSON") from None

    def _begin_control(self, lease: Lease, lease_timeout_s: float) -> LeaseKeeper:
        keeper = LeaseKeeper(self.url, self._auth(), lease.lease, lease_timeout_s * RENEW_FRACTION)
        self._lease, self._keeper = lease, keeper
        keeper.start()
        return keeper

    def _end_control(self) -> bool:
        """Stop the keeper; whether the lease was lost."""
        keeper, self._keeper = self._keeper, None
        lost = keeper is not None and keeper.lost.is_set()
        if keeper is not None:
            keeper.stop()
        return lost

    def _forget_lease(self) -> None:
        self._lease = None

    def _stream_core(self, rate_hz: float) -> _Core:
        return _Core(self.url, rate_hz, self._auth(), self._check)

    def _in_control(self) -> None:
        if self._lease is not None:
            raise RuntimeError("this console is already inside control(): one block at a time")

    def __repr__(self) -> str:
        held = f", in control as {self._lease.owner!r}" if self._lease else ""
        return f"{type(self).__name__}({self.url!r}{held})"
