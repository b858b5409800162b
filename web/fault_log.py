"""The page's fault history: every fault the loop reported, when it was raised and cleared, on the console's clock.

A snapshot carries the active faults with their loop time (``Fault.t_s``); ``FaultLog.update`` turns that into
wall-clock times (the loop's time now is the snapshot's, so a fault raised ``snap.t_s - f.t_s`` ago was raised
then on the wall clock), notes the faults it has not seen before (the page toasts each once) and marks the ones
that are no longer active as cleared. ``wall_clock`` formats a time for the page.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, replace

from controller.types import Snapshot
from hardware.base import Fault

#: Faults kept in the history (the oldest go first).
FAULT_LOG_LEN = 50


@dataclass(frozen=True)
class LoggedFault:
    """A fault and when, on the console's wall clock [s since the epoch], it was raised and cleared (None: active)."""

    fault: Fault
    raised_wall_s: float
    cleared_wall_s: float | None = None


def wall_clock(t_s: float) -> str:
    """``HH:MM:SS.mmm`` on the console's local clock."""
    return time.strftime("%H:%M:%S", time.localtime(t_s)) + f".{int(t_s * 1000) % 1000:03d}"


class FaultLog:
    """Written by the page's status pass only."""

    def __init__(self, maxlen: int = FAULT_LOG_LEN) -> None:
        self._maxlen = maxlen
        self._entries: OrderedDict[tuple[str, float], LoggedFault] = OrderedDict()

    def update(self, snap: Snapshot, now_wall_s: float) -> list[LoggedFault]:
        """Take the faults of ``snap``; the ones not seen before (oldest first)."""
        active = {(f.code, f.t_s): f for f in snap.faults}
        new = []
        for key, f in active.items():
            if key not in self._entries:
                entry = LoggedFault(f, now_wall_s - max(0.0, snap.t_s - f.t_s))
                self._entries[key] = entry
                new.append(entry)
        for key, entry in self._entries.items():
            if entry.cleared_wall_s is None and key not in active:
                self._entries[key] = replace(entry, cleared_wall_s=now_wall_s)
        while len(self._entries) > self._maxlen:
            self._entries.popitem(last=False)
        return new

    def active(self) -> list[LoggedFault]:
        return [e for e in self._entries.values() if e.cleared_wall_s is None]

    def history(self) -> list[LoggedFault]:
        """Every fault kept, oldest first."""
        return list(self._entries.values())
