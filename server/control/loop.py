"""The fixed-rate control loop: one thread runs the tick (``server.control.tick``) over any ``hardware.Arm``.

Implements ``server.console.seams.ControlLink`` in-process: commands go in through ``submit`` (answered by the
tick that applied them), snapshots come out through ``latest``, ``subscribe`` and ``wait_tick``. Served loops are
paced to the wall clock with absolute deadlines (``server.control.pacing``); headless runs (``run_ticks``) go as
fast as the machine allows.
"""

from __future__ import annotations

import threading
import time

from controller.commands import CommandRefused
from controller.types import LoopStats, Snapshot
from hardware.world import SimWorld
from server.control.pacing import run_paced, set_realtime
from server.control.tick import LoopTick
from server.ipc.subscriptions import Subscription


class ControlLoop(LoopTick):
    """Runs the control tick over ``arm`` with ``controller`` at ``rate_hz`` (the arguments of ``LoopTick``)."""

    # --- API for other threads (server.console.seams.ControlLink) ----------------------------------------
    @property
    def simulated(self) -> bool:
        return self.world is not None

    @property
    def force_limit_n(self) -> float:
        return self.controller.force_limit_n

    def world_state(self) -> SimWorld | None:
        """The simulated world as applied (``ControlLink.world``)."""
        return None if self.world is None else self.world.world

    def latest(self) -> Snapshot | None:
        """The newest snapshot (immutable), or None before the first tick."""
        return self._latest

    def subscribe(self, maxlen: int = 20_000) -> Subscription:
        """A queue that receives every tick's snapshot from now on (drops counted if it overflows)."""
        return self._subs.subscribe(maxlen)

    def unsubscribe(self, sub: Subscription) -> None:
        self._subs.unsubscribe(sub)

    @property
    def stats(self) -> LoopStats:
        return self._timing.compute()

    def wait_tick(self, after: int, timeout_s: float) -> Snapshot | None:
        """Block until a snapshot with tick > ``after`` exists (or the timeout); returns the latest."""
        deadline = time.monotonic() + timeout_s
        while True:
            snap = self._latest
            if snap is not None and snap.tick > after:
                return snap
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return snap
            time.sleep(min(remaining, max(self.period_s / 2, 0.0005)))

    # --- thread ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Run the loop in its own thread (paced when ``paced``)."""
        self._thread.start(self._run)

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread after its current tick (the arm keeps its state; callers disable/close it)."""
        self._thread.stop(timeout_s)
        self._inbox.fail_pending(CommandRefused("control loop stopped"))

    @property
    def running(self) -> bool:
        return self._thread.running

    def run_ticks(self, n: int) -> Snapshot | None:
        """Run ``n`` ticks unpaced in the calling thread; returns the last snapshot."""
        snap = None
        for _ in range(n):
            snap = self.tick()
        return snap

    def _set_realtime(self) -> None:
        """SCHED_FIFO for this thread when asked (``pacing.set_realtime``); the reason kept if refused."""
        self.rt_error = set_realtime(self.rt_priority) or self.rt_error

    def _run(self, running: threading.Event) -> None:
        self._set_realtime()
        run_paced(self.tick, self.clock, self.sleep, self.period_s if self.paced else None, running)
