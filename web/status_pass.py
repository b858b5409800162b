"""The page's status pass, every STATUS_PERIOD_S: what the port says beyond the snapshot, into every panel.

One pass reads the lock's owner, the simulated world, the virtual fixtures and (every RECORDINGS_PERIOD_S) the
running recordings from the port; takes the snapshot's faults into the fault log (a toast with the reason to
every browser for each new fault, open until the operator closes it or the fault clears); redraws the fixtures;
notifies every browser when the stability guard starts or stops acting and when push mode finds no contact;
renews the lease of each browser holding the lock (a connected holder keeps it) and notices a lease lost on the
server side (taken over or expired); and writes the status strip (``web.strip``: a new one every pass, which is
how the browser knows it is up to date), the details, the lock owner, the faults tab, the contact detector's bars
(``web.collision_panel``) and the fixtures tab into every panel.
"""

from __future__ import annotations

import contextlib
import time
from html import escape

import viser

from controller.types import Snapshot
from web.collision_panel import bars_html
from web.fault_log import FaultLog, LoggedFault, wall_clock
from web.feedback import notify
from web.fixtures_panel import FixturesView
from web.port import ConsolePort, RecordingRun, RequestRefused
from web.push_watch import PushWatch
from web.session import Session
from web.status import details_markdown, fault_markdown
from web.strip import StripFacts, strip_html
from web.world_shown import WorldShown

#: Status strip, fault log, lock owner and lease renewal [s] (the browser calls a strip older than
#: ``web.layout.STALE_AFTER_S`` stale: keep this well under it).
STATUS_PERIOD_S = 0.2
#: The running recordings are read this often [s] (their elapsed time is computed every pass).
RECORDINGS_PERIOD_S = 1.0
FREE_TEXT = "Control: free"


def owner_markdown(owner: str | None) -> str:
    """Who holds the lock, for every panel (the name escaped: any front end may choose it)."""
    return f"Control: **{escape(owner)}**" if owner else FREE_TEXT


def faults_tab_markdown(active: list[LoggedFault], history: list[LoggedFault]) -> str:
    """The Faults tab: the active faults apart from the history (times on the console's clock)."""
    return (
        f"**Active faults ({len(active)})**\n\n{fault_markdown(active)}\n\n"
        f"**History** (newest first; raised and cleared on the console's clock)\n\n{fault_markdown(history)}"
    )


class StatusPass:
    """The status pass of one page (run by its update thread); ``owner_text`` is what a new panel shows."""

    def __init__(self, port: ConsolePort, server: viser.ViserServer, world: WorldShown) -> None:
        self.port = port
        self.server = server
        self.world = world
        self.fixtures = FixturesView(server.scene)
        self.owner_text = FREE_TEXT
        self.fault_log = FaultLog()
        self.push = PushWatch()
        self._recordings: tuple[RecordingRun, ...] = ()
        self._next_recordings_t = 0.0
        self._next_t = 0.0
        self._seq = 0
        self._tick = (-1, time.monotonic())  # the newest tick seen and when it was first seen
        #: The toasts of the active faults, by fault (removed when it clears).
        self._toasts: dict[LoggedFault, list[viser.NotificationHandle]] = {}

    def due(self, now: float) -> bool:
        """Whether a pass is due at ``now`` [s, monotonic]; the next one is then STATUS_PERIOD_S later."""
        if now < self._next_t:
            return False
        self._next_t = now + STATUS_PERIOD_S
        return True

    def _facts(self, snap: Snapshot, owner: str | None, push_warning: str | None) -> StripFacts:
        now = time.monotonic()
        if snap.tick != self._tick[0]:
            self._tick = (snap.tick, now)
        if now >= self._next_recordings_t:
            self._next_recordings_t = now + RECORDINGS_PERIOD_S
            self._recordings = self.port.recordings_running()
        self._seq += 1
        active = tuple(self.fault_log.active())
        return StripFacts(owner, active, self._recordings, push_warning, now - self._tick[1], time.time(), self._seq)

    def run(self, sessions: list[Session], snap: Snapshot) -> None:
        status = self.port.control_status()
        owner = status.owner if status.held else None
        new_faults = self.fault_log.update(snap, time.time())
        self._clear_toasts()
        self.world.sync(self.port.world())
        config, names = self.port.fixtures(), self.port.fixture_names()
        with self.server.atomic():
            self.fixtures.show(config)
        event = self.fixtures.stability_event(snap)
        push_warning, push_new = self.push.update(snap)
        strip = strip_html(snap, self._facts(snap, owner, push_warning))
        details = details_markdown(snap, self.port.backend)
        bars = bars_html(snap.step.collision)
        faults = faults_tab_markdown(self.fault_log.active(), self.fault_log.history())
        self.owner_text = owner_markdown(owner)
        for s in sessions:
            lease = s.lease
            if lease is not None and not self._still_holds(s, lease) and s.lease == lease:
                s.lose_control()  # taken over or expired on the server side
                notify(s, "Control lost", f"The control lock is now held by {status.owner or 'nobody'}")
            for e in new_faults:
                self._toast(s, e)
            if event is not None:
                notify(s, *event, color="orange")
            if push_new and push_warning:
                notify(s, "Push: no contact", push_warning, color="orange")
            self._show(s, strip, details, faults, bars)
            s.panel.fixtures.show(config, names, snap.step.ee_position_m)

    def _toast(self, s: Session, e: LoggedFault) -> None:
        f = e.fault
        body = f"{f.message} ({f.source}, {wall_clock(e.raised_wall_s)}). The arm is stopped: Reset faults once the"
        handle = notify(s, f"FAULT {f.code}", body + " cause is gone.", close_s=None)
        if handle is not None:
            self._toasts.setdefault(e, []).append(handle)

    def _clear_toasts(self) -> None:
        """Remove the toasts of faults that are no longer active (on pages that are still there)."""
        active = {(e.fault.code, e.fault.t_s) for e in self.fault_log.active()}
        for e in [e for e in self._toasts if (e.fault.code, e.fault.t_s) not in active]:
            for handle in self._toasts.pop(e):
                with contextlib.suppress(Exception):  # its browser may have left
                    handle.remove()

    def _show(self, s: Session, strip: str, details: str, faults: str, bars: str) -> None:
        p = s.panel
        p.status.content = strip  # every pass: a new strip tells the browser it is up to date
        shown = ((p.details, details), (p.owner, self.owner_text), (p.faults, faults), (p.collision_bars, bars))
        for handle, text in shown:
            if handle.content != text:
                handle.content = text

    def _still_holds(self, s: Session, lease: str) -> bool:
        """Whether ``lease`` still holds the lock; renews it (a connected holder keeps its lease; it ends
        when the browser disconnects)."""
        try:
            self.port.renew(s.token, lease)
            return True
        except RequestRefused:
            return False
