"""How late the console's event loop runs: ``GET /api/health``'s ``loop_lag_ms``.

``LoopLag.run()`` (a task on the event loop the app serves from) sleeps ``PERIOD_S`` over and over and notes how
much later than asked each sleep ended: the time the loop was busy with something else (a handler that blocked it,
a viewer flood, the CPU taken by other processes). ``max_ms()`` is the worst of the last ``WINDOW_S``. The control
process stops the arm when the console's heartbeat (sent only while this loop turns) is 0.5 s late, so this
figure says how close the console came to that.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable

#: How often the loop is sampled [s].
PERIOD_S = 0.05
#: The window ``max_ms`` looks back over [s].
WINDOW_S = 10.0


class LoopLag:
    """The event loop's lag over the last ``WINDOW_S`` (``clock``: monotonic seconds, for tests)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lags: deque[tuple[float, float]] = deque()  # (when [s], lag [s]), oldest first

    def note(self, now_s: float, lag_s: float) -> None:
        """One sample: at ``now_s`` the loop ran ``lag_s`` late."""
        lags = self._lags
        while lags and lags[0][0] < now_s - WINDOW_S:
            lags.popleft()
        lags.append((now_s, max(0.0, lag_s)))

    def max_ms(self) -> float:
        """The largest lag of the last ``WINDOW_S`` [ms] (0 before the first sample)."""
        now = self._clock()
        return 1000.0 * max((lag for t, lag in self._lags if t >= now - WINDOW_S), default=0.0)

    async def run(self) -> None:
        """Sample the running event loop until cancelled."""
        while True:
            asked = self._clock() + PERIOD_S
            await asyncio.sleep(PERIOD_S)
            now = self._clock()
            self.note(now, now - asked)
