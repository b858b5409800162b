"""The page's slow pass, every STATUS_PERIOD_S: what the port says beyond the snapshot, into every panel.

One pass reads the lock's owner, the simulated world and the virtual fixtures from the port; adds the
snapshot's new faults to the fault log; redraws the fixtures; notifies every browser when the stability guard
starts or stops acting; renews the lease of each browser holding the lock (a connected holder keeps it) and
notices a lease lost on the server side (taken over or expired); and writes the status strip, the lock owner
and the fault log into every panel.
"""

from __future__ import annotations

from collections import deque

import viser

from controller.types import Snapshot
from hardware.base import Fault
from web.feedback import notify
from web.fixtures_panel import FixturesView
from web.port import ConsolePort, RequestRefused
from web.session import Session
from web.status import fault_markdown, status_markdown
from web.world_shown import WorldShown

#: Status strip, fault log, lock owner and lease renewal [s].
STATUS_PERIOD_S = 0.2
FAULT_LOG_LEN = 50
FREE_TEXT = "Control: free"


class StatusPass:
    """The status pass of one page (run by its update thread); ``owner_text`` is what a new panel shows."""

    def __init__(self, port: ConsolePort, server: viser.ViserServer, world: WorldShown) -> None:
        self.port = port
        self.server = server
        self.world = world
        self.fixtures = FixturesView(server.scene)
        self.owner_text = FREE_TEXT
        self._fault_log: deque[Fault] = deque(maxlen=FAULT_LOG_LEN)
        self._seen_faults: set[tuple[str, float]] = set()
        self._next_t = 0.0

    def due(self, now: float) -> bool:
        """Whether a pass is due at ``now`` [s, monotonic]; the next one is then STATUS_PERIOD_S later."""
        if now < self._next_t:
            return False
        self._next_t = now + STATUS_PERIOD_S
        return True

    def run(self, sessions: list[Session], snap: Snapshot) -> None:
        status = self.port.control_status()
        owner_text = f"Control: **{status.owner}**" if status.held else FREE_TEXT
        self._log_faults(snap)
        self.world.sync(self.port.world())
        with self.server.atomic():
            self.fixtures.show(self.port.fixtures())
        event = self.fixtures.stability_event(snap)
        if event is not None:
            for s in sessions:
                notify(s, *event, color="orange")
        md = status_markdown(snap, self.port.backend, status.owner if status.held else None)
        faults = fault_markdown(list(self._fault_log))
        for s in sessions:
            lease = s.lease
            if lease is not None and not self._still_holds(s, lease) and s.lease == lease:
                s.lose_control()  # taken over or expired on the server side
                notify(s, "Control lost", f"The control lock is now held by {status.owner or 'nobody'}")
            s.panel.status.content = md
            s.panel.owner.content = owner_text
            s.panel.faults.content = faults
        self.owner_text = owner_text

    def _log_faults(self, snap: Snapshot) -> None:
        for f in snap.faults:
            key = (f.code, f.t_s)
            if key not in self._seen_faults:
                self._seen_faults.add(key)
                self._fault_log.append(f)

    def _still_holds(self, s: Session, lease: str) -> bool:
        """Whether ``lease`` still holds the lock; renews it (a connected holder keeps its lease; it ends
        when the browser disconnects)."""
        try:
            self.port.renew(s.token, lease)
            return True
        except RequestRefused:
            return False
