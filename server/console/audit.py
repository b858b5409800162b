"""The audit trail: every command and every lock operation into the running recordings' ``/events``.

One message per command (``"event": "command"``) with ``kind`` (the command's type name, or the REST route /
WebSocket command a refusal at the hub stopped before a command existed), ``owner`` (the lease holder's name;
``"api"`` for a REST or WebSocket request without a valid lease, ``"page"`` for the viser page's), the
command's fields (``command``), the time (``t_s``: seconds since the recording started, by the recorder;
``wall_time_s``: epoch seconds when the outcome was known; ``tick`` and ``loop_t_s``: the loop's newest tick
and its time then) and the ``outcome``: ``"accepted"``, or ``"refused"`` with its ``reason``.

The outcome of a command the hub passed on is known when the loop answers its future: a done-callback writes
the entry (it runs in the thread that answers the future, the loop's thread in-process: it only builds one
small dict and queues it; the command's fields are turned into JSON values beforehand, in the caller's thread,
and nothing here blocks the caller). A command refused at the hub (no or wrong token, lease of someone else,
a simulated-world value without a simulated world) is logged as refused with the reason the caller gets
(the reason texts never contain the token). Lock operations: ``lock_acquired``, ``lock_forced``,
``lock_released``, ``lock_expired`` (accepted, with ``owner``), and ``lock_acquire`` / ``lock_release``
refused with their reason. Authentication (``server.console.access``): ``auth_failed`` (a wrong token) and
``auth_limited`` (an address refused with 429), each with the request's ``kind`` and ``address``. Every entry
written while a REST or WebSocket request is handled carries that client's ``address`` (``CLIENT_ADDRESS``, set
by ``server.console.app``), so each success and failure of taking control says where it came from.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import Future
from contextvars import ContextVar
from dataclasses import asdict
from typing import Any

from controller.commands import Command, CommandRefused
from server.console.seams import ControlLink, RecordingStore

#: ``owner`` of a request from the REST API or the WebSocket that holds no valid lease.
API = "api"
#: ``owner`` of a request from the viser page that holds no valid lease.
PAGE = "page"
#: The address of the client whose request is being handled (None outside one); ``address`` of each entry.
CLIENT_ADDRESS: ContextVar[str | None] = ContextVar("wpconsole_client_address", default=None)


def _address() -> dict[str, str]:
    address = CLIENT_ADDRESS.get()
    return {} if address is None else {"address": address}


def command_fields(command: Command) -> dict[str, Any]:
    """The command's fields as JSON values (nested dataclasses as objects, tuples as lists)."""
    return json.loads(json.dumps(asdict(command), default=str))  # type: ignore[no-any-return]


def refusal_reason(exc: BaseException) -> str:
    """The reason a caller gets for ``exc`` (``args[0]`` of a refusal, else its text)."""
    if isinstance(exc, CommandRefused) and exc.args:
        return str(exc.args[0])
    return str(exc.args[0]) if exc.args else type(exc).__name__


class Audit:
    """Writes the trail into ``recordings()`` (nothing when there are none); ``link`` gives the loop's time."""

    def __init__(self, link: ControlLink, recordings: Callable[[], RecordingStore | None]) -> None:
        self._link = link
        self._recordings = recordings

    def _times(self) -> dict[str, Any]:
        snap = self._link.latest()
        return {
            "wall_time_s": time.time(),
            "tick": None if snap is None else snap.tick,
            "loop_t_s": None if snap is None else snap.t_s,
        }

    def _log(self, message: dict[str, Any]) -> None:
        recs = self._recordings()
        if recs is not None:
            recs.log("/events", {**_address(), **message})

    def command(self, command: Command, owner: str) -> None:
        """``/command``: an accepted operator command with its owner and fields."""
        recs = self._recordings()
        if recs is not None:
            recs.log("/command", {"kind": type(command).__name__, "owner": owner, **command_fields(command)})

    def watch(self, fut: Future[None], command: Command, owner: str) -> None:
        """Log ``command`` of ``owner`` with its outcome once the loop answers ``fut`` (never waits)."""
        if self._recordings() is None:
            return
        entry = {"event": "command", "kind": type(command).__name__, "owner": owner, "command": command_fields(command)}
        entry |= _address()  # the answer comes in another thread: the request's address is taken now

        def done(f: Future[None]) -> None:
            if f.cancelled():
                outcome: dict[str, Any] = {"outcome": "refused", "reason": "cancelled"}
            else:
                exc = f.exception()
                outcome = {"outcome": "accepted"}
                if exc is not None:
                    outcome = {"outcome": "refused", "reason": refusal_reason(exc)}
            self._log({**entry, **outcome, **self._times()})

        fut.add_done_callback(done)

    def refused(self, kind: str, owner: str, reason: str, command: Command | None = None) -> None:
        """Log a command the hub refused before the loop saw it (token, lease, backend)."""
        if self._recordings() is None:
            return
        fields = None if command is None else command_fields(command)
        entry = {"event": "command", "kind": kind, "owner": owner, "command": fields}
        self._log({**entry, "outcome": "refused", "reason": reason, **self._times()})

    def lock(self, event: str, owner: str, reason: str | None = None, **fields: Any) -> None:
        """A lock operation: accepted when ``reason`` is None, else refused with it."""
        outcome = {"outcome": "accepted"} if reason is None else {"outcome": "refused", "reason": reason}
        self._log({"event": event, "owner": owner, **fields, **outcome, **self._times()})
