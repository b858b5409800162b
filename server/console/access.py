"""Who may do what on the REST API and the WebSocket: the operator token, the viewer token, per client address.

Roles: the operator token (``token``) reads and writes as before (the control lease still decides who commands);
the viewer token (``viewer_token``) reads and streams, and every write with it is 403. Reads need a token, either,
when ``read_requires_token`` (its default: true off loopback, ``server.settings``); otherwise a read's token is not
looked at (today's loopback behaviour). ``GET /api/health`` is always open (a liveness probe, no arm state).

Which requests are writes has one source: REST routes with the ``Operator`` dependency (``Holder`` includes it;
``server.console.routes.deps``), which are exactly the routes of ``WRITE_METHODS`` (tests/test_roles_rules.py checks
every route), and every WebSocket command. Reads are the routes with ``Reader`` and the WebSocket's stream.

A token that is neither is a failed authentication: 401 (the issue's wording; it was 403), counted per client address
(``server.console.ratelimit``) and an ``/events`` entry ``auth_failed`` with the address and the request's kind;
once an address has ``auth_failures_per_min`` of them within a minute, every request of it that carries a token is
429 with ``Retry-After`` (``auth_limited`` in ``/events``) before its token is compared. A missing token is not a
failure (401 where a token is needed). The writes' own token check stays the hub's (its messages and audit entries
are today's); ``before_write`` and ``failed`` wrap it. No token value is ever written anywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, TypeVar

from server.console.audit import API, Audit
from server.console.auth import TokenCheck
from server.console.ratelimit import FailureLimit, TooManyFailures
from server.errors import Forbidden, Unauthorized, WrongToken

Role = Literal["operator", "viewer"]
T = TypeVar("T")
#: The HTTP methods of the REST routes that change something (each has the ``Operator`` dependency).
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
#: REST paths every client may read without a token.
OPEN_PATHS = frozenset({"/api/health"})
MISSING_READ = "missing token: reading this console needs the viewer or operator token (Authorization: Bearer <token>)"
VIEWER_WRITE = "the viewer token reads only: this change needs the operator token"


class Access:
    """The role checks of one console. operator: the hub's operator-token check (401 missing or wrong)."""

    def __init__(
        self,
        operator: Callable[[str | None], None],
        audit: Audit,
        *,
        viewer_token: str | None = None,
        reads_need_token: bool = False,
        failures_per_min: int | None = None,
    ) -> None:
        self._operator = operator
        self._viewer = None if viewer_token is None else TokenCheck(viewer_token)
        self.audit = audit
        self.reads_need_token = reads_need_token
        self.limit = None if failures_per_min is None else FailureLimit(failures_per_min)

    def _checked_limit(self, address: str, kind: str) -> None:
        if self.limit is None:
            return
        try:
            self.limit.check(address)
        except TooManyFailures as exc:
            self.audit.lock("auth_limited", API, reason=str(exc.args[0]), kind=kind, address=address)
            raise

    def failed(self, address: str, kind: str, reason: str) -> None:
        """Count a wrong token of ``address`` and put it in ``/events``."""
        if self.limit is not None:
            self.limit.failed(address)
        self.audit.lock("auth_failed", API, reason=reason, kind=kind, address=address)

    def is_viewer(self, token: str | None) -> bool:
        return self._viewer is not None and token is not None and self._viewer.matches(token)

    def role(self, token: str | None, address: str, kind: str) -> Role | None:
        """None without a token; the token's role; 429 while ``address`` is limited; 401 (counted) for a wrong one."""
        if not token:
            return None
        self._checked_limit(address, kind)
        try:
            self._operator(token)
        except WrongToken as exc:
            if self.is_viewer(token):
                return "viewer"
            self.failed(address, kind, str(exc.args[0]) if exc.args else "wrong token")
            raise
        return "operator"

    def read(self, token: str | None, address: str, kind: str) -> Role | None:
        """Read access: open (the token not looked at) unless ``reads_need_token``; then 401 without a token."""
        if not self.reads_need_token:
            return None
        role = self.role(token, address, kind)
        if role is None:
            raise Unauthorized(MISSING_READ)
        return role

    def before_write(self, token: str | None, address: str, kind: str) -> None:
        """Before the hub checks a write's operator token: 429 while ``address`` is limited, 403 for the viewer's."""
        if not token:
            return
        self._checked_limit(address, kind)
        if self.is_viewer(token):
            raise Forbidden(VIEWER_WRITE)

    def write(self, token: str | None, address: str, kind: str, check: Callable[[], T]) -> T:
        """``before_write``, then ``check()`` (the hub's check of the operator token, or a hub call that makes it):
        its result; a wrong token is counted."""
        self.before_write(token, address, kind)
        try:
            return check()
        except WrongToken as exc:
            if token:
                self.failed(address, kind, str(exc.args[0]) if exc.args else "wrong token")
            raise
