"""State changes that never block: enable, disable, stop and reset as requests, walked one controlword per SYNC.

``enable()`` / ``disable()`` / ``stop()`` / ``reset()`` of the driver only record the request here and return.
Every tick, ``controlword(i, state)`` gives the controlword that moves drive ``i`` one CiA 402 step toward
the request (it goes out in RPDO1 before the SYNC); the drives' statuswords come back in TPDO1 and
``progress()`` tells what finished or timed out, on the SYNC clock (so a stalled loop cannot fake time):

- enable: all drives in OPERATION ENABLED; not within ``timeout_s`` (1 s) -> ``enable_timeout`` with the
  drives that did not get there (the driver then disables all).
- reset: drives in FAULT get a rising edge of controlword bit 7 (0x00, then 0x80, repeated while they stay
  in FAULT), quick-stopped drives get disable voltage, rebooted drives are re-configured (by the driver);
  done when every drive answered a SYNC after the request out of FAULT and QUICK STOP; not within
  ``timeout_s`` -> ``reset_timeout`` naming the drives still there. A reset ends disabled: never enables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from hardware.elmo import cia402
from hardware.elmo.cia402 import Goal, State

STATE_CHANGE_TIMEOUT_S = 1.0
_HALTED = (State.FAULT, State.FAULT_REACTION, State.QUICK_STOP_ACTIVE, State.NOT_READY)


class Outcome(Enum):
    NONE = "none"
    ENABLE_TIMEOUT = "enable_timeout"
    RESET_DONE = "reset_done"
    RESET_TIMEOUT = "reset_timeout"


@dataclass
class _Reset:
    since_sync: int
    deadline_sync: int
    #: Drive indices still to be re-configured (rebooted); the driver removes them when done.
    pending: set[int] = field(default_factory=set)


@dataclass(frozen=True)
class Progress:
    """What one ``progress()`` call found: the outcome and the drives it concerns (index, state)."""

    outcome: Outcome
    drives: tuple[tuple[int, State], ...] = ()


class StateWalk:
    """The requested goal of all drives and the walk toward it (tick thread; requests from the same thread,
    ``request_stop`` also from the notifier thread: plain attribute writes)."""

    def __init__(self, n: int, period_s: float, timeout_s: float = STATE_CHANGE_TIMEOUT_S) -> None:
        self.n = n
        self.timeout_syncs = max(1, math.ceil(timeout_s / period_s - 1e-9))
        self.goal = Goal.DISABLED
        self.stopped = False
        self.enable_deadline: int | None = None
        self.reset: _Reset | None = None
        self.last_cw = [0] * n
        #: Enable only this drive (bring-up jogs one joint at a time); None: all drives.
        self.only: int | None = None

    @property
    def resetting(self) -> bool:
        return self.reset is not None

    def request_enable(self, sync_count: int, only: int | None = None) -> None:
        if self.goal is not Goal.ENABLED or only != self.only:
            self.goal = Goal.ENABLED
            self.only = only
            self.enable_deadline = sync_count + self.timeout_syncs

    def targets(self, i: int) -> bool:
        """Drive ``i`` is one the request is about (all, or the one enabled alone)."""
        return self.only is None or self.only == i

    def request_disable(self) -> None:
        self.goal = Goal.DISABLED
        self.enable_deadline = None

    def request_stop(self) -> None:
        """Quick stop, latched until a reset completes (cancels a reset under way)."""
        self.stopped = True
        self.goal = Goal.QUICK_STOP
        self.enable_deadline = None
        self.reset = None

    def request_reset(self, sync_count: int, reconfigure: set[int]) -> None:
        self.goal = Goal.DISABLED
        self.enable_deadline = None
        self.reset = _Reset(sync_count, sync_count + self.timeout_syncs, set(reconfigure))

    def reconfigured(self, i: int) -> None:
        reset = self.reset
        if reset is not None:
            reset.pending.discard(i)

    def controlword(self, i: int, state: State, faulted: bool) -> int:
        """Bits 0-3 and 7 of the controlword that moves drive ``i`` one step toward the request."""
        reset = self.reset
        if reset is not None:
            if i in reset.pending or state is State.QUICK_STOP_ACTIVE:
                cw = cia402.CW_DISABLE_VOLTAGE
            elif state is State.FAULT:
                # A rising edge of bit 7: 0x80 after anything without it, then 0x00 again (retry).
                cw = cia402.CW_DISABLE_VOLTAGE if self.last_cw[i] & cia402.CW_FAULT_RESET else cia402.CW_FAULT_RESET
            else:
                cw = cia402.next_controlword(state, Goal.DISABLED)
        else:
            goal = Goal.QUICK_STOP if self.stopped else self.goal if self.targets(i) else Goal.DISABLED
            if faulted and goal is Goal.ENABLED:
                goal = Goal.QUICK_STOP
            cw = cia402.next_controlword(state, goal)
        self.last_cw[i] = cw
        return cw

    def progress(self, states: list[State], seen: list[int], sync_count: int) -> Progress:
        """Check the request against the drives' latest states (``seen``: SYNC count of each one's TPDO1)."""
        reset = self.reset
        if reset is not None:
            fresh = all(s > reset.since_sync for s in seen)
            if not reset.pending and fresh and not any(s in _HALTED for s in states):
                self.reset = None
                self.stopped = False
                return Progress(Outcome.RESET_DONE)
            if sync_count >= reset.deadline_sync:
                self.reset = None
                bad = tuple(
                    (i, s)
                    for i, s in enumerate(states)
                    if i in reset.pending or s in _HALTED or seen[i] <= reset.since_sync
                )
                return Progress(Outcome.RESET_TIMEOUT, bad)
            return Progress(Outcome.NONE)
        if self.enable_deadline is not None:
            if all(s is State.OPERATION_ENABLED for i, s in enumerate(states) if self.targets(i)):
                self.enable_deadline = None
            elif sync_count >= self.enable_deadline:
                self.enable_deadline = None
                self.goal = Goal.DISABLED
                bad = tuple(
                    (i, s) for i, s in enumerate(states) if self.targets(i) and s is not State.OPERATION_ENABLED
                )
                return Progress(Outcome.ENABLE_TIMEOUT, bad)
        return Progress(Outcome.NONE)
