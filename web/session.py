"""The browsers on the operator page: one ``Session`` per connected client, kept in ``Sessions``.

A session is what the page knows of one browser: its panel and owner name, and while it holds the control
lock its token and lease (kept server-side, never left in the page), the hand gizmo, the hand's drag target,
the gains it sent last and its recording. ``Sessions`` guards the table with one lock and hands out copies,
so no lock of the page is held while a GUI value is assigned or the port is called.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import viser

from controller.types import Gains

if TYPE_CHECKING:
    from web.panel import ClientPanel


@dataclass
class Session:
    """One connected browser. token/lease: set while it holds the control lock."""

    client: viser.ClientHandle
    panel: ClientPanel
    owner: str
    token: str | None = None
    lease: str | None = None
    gizmo: viser.TransformControlsHandle | None = None
    drag_target_m: np.ndarray | None = None
    #: (sent at [s, monotonic], gains): what this browser sent last, the base of its next gains change.
    pending_gains: tuple[float, Gains] | None = None
    recording_id: str | None = None

    def lose_control(self) -> None:
        """Forget the lease (released here, or taken over or expired on the server side): the inputs are
        disabled and the hand gizmo removed."""
        self.lease = None
        self.panel.set_owned(False)
        if self.gizmo is not None:
            gizmo, self.gizmo = self.gizmo, None
            gizmo.remove()


class Sessions:
    """The sessions by client id, behind one lock; every list returned is a copy."""

    def __init__(self) -> None:
        self._by_id: dict[int, Session] = {}
        self._lock = threading.Lock()

    def add(self, session: Session) -> None:
        with self._lock:
            self._by_id[session.client.client_id] = session

    def pop(self, client_id: int) -> Session | None:
        with self._lock:
            return self._by_id.pop(client_id, None)

    def take_all(self) -> list[Session]:
        """Every session, removed from the table (the page stops)."""
        with self._lock:
            sessions = list(self._by_id.values())
            self._by_id.clear()
        return sessions

    def get(self, client_id: int) -> Session | None:
        with self._lock:
            return self._by_id.get(client_id)

    def all(self) -> list[Session]:
        with self._lock:
            return list(self._by_id.values())

    def ids(self) -> list[int]:
        with self._lock:
            return list(self._by_id)

    def holder(self) -> int | None:
        """The client id holding the control lock through this page, if any."""
        with self._lock:
            return next((cid for cid, s in self._by_id.items() if s.lease is not None), None)

    def lease_of(self, client_id: int) -> tuple[str | None, str] | None:
        """(token, lease) of a client holding the control lock through this page, else None."""
        s = self.get(client_id)
        return None if s is None or s.lease is None else (s.token, s.lease)
