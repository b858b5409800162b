"""One time base for a recording: the ``log_time`` of every message of every channel [ns since the epoch].

The clock starts at the wall-clock time the recording started and runs on the monotonic clock from there. The arm's
time (``Snapshot.t_s``) is mapped onto it segment by segment: a segment starts at the clock's reading when its
first sample arrives, and its samples follow their own arm time from there, so the spacing of ticks in the file is
the loop's, exactly. A new control process restarts the arm's time (and the tick) at zero: that sample starts a new
segment where the clock is then (``sample`` says so; the recording marks it with an event), so the data after the
restart lies after the data before it, never clamped onto the start, never going back. Messages without an arm time
(events, commands) take ``now_ns``: the segment's start plus the monotonic time since, never before the last sample.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class RecordingClock:
    """The clock of one recording (``mono_ns``: the monotonic clock, for tests)."""

    def __init__(self, mono_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self._mono_ns = mono_ns
        #: The recording's start [ns since the epoch]: the clock's zero on the wall.
        self.start_ns = time.time_ns()
        self._seg_ns = self.start_ns
        self._seg_mono_ns = mono_ns()
        self._seg_t_s: float | None = None
        self._last_ns = self.start_ns
        self._last_t_s = -math.inf
        self._last_tick = 0
        #: Segments started after the first (control-process restarts seen).
        self.restarts = 0

    def now_ns(self) -> int:
        """The clock now (for a message without arm time): the segment's start plus the monotonic time since."""
        return max(self._seg_ns + self._mono_ns() - self._seg_mono_ns, self._last_ns)

    def sample(self, t_s: float, tick: int) -> tuple[int, bool]:
        """The ``log_time`` of a sample of arm time ``t_s`` [s] and ``tick``; True when it starts a new segment
        (its time or tick went back: a new control process)."""
        if not math.isfinite(t_s):
            return self.now_ns(), False
        restarted = self._seg_t_s is not None and (t_s <= self._last_t_s or tick <= self._last_tick)
        if self._seg_t_s is None or restarted:
            self._seg_ns = max(self.now_ns(), self._last_ns + restarted)
            self._seg_mono_ns = self._mono_ns()
            self._seg_t_s = t_s
            self.restarts += restarted
        t_ns = self._seg_ns + int((t_s - self._seg_t_s) * 1e9)
        self._last_ns = max(self._last_ns, t_ns)
        self._last_t_s, self._last_tick = t_s, tick
        return t_ns, restarted
