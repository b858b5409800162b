"""The loop's timing statistics: ring buffers of tick periods and compute times, percentiles now and then.

``record`` runs every tick and only stores two floats; ``compute`` (every ``STATS_EVERY`` ticks) takes the
percentiles with ``np.partition`` (linear time) instead of a sort, so the tick that recomputes them is not the
one that overruns.
"""

from __future__ import annotations

import math

import numpy as np

from controller.types import LoopStats

#: How many periods/ticks the timing statistics look back over.
STATS_WINDOW = 2000
#: Statistics are recomputed every this many ticks (percentiles are not free).
STATS_EVERY = 100


def _p99(values: np.ndarray) -> float:
    """The 99th percentile of ``values`` (linear interpolation between the two nearest ranks, as ``np.percentile``)."""
    n = values.shape[0]
    rank = 0.99 * (n - 1)
    lo = math.floor(rank)
    hi = min(lo + 1, n - 1)
    part = np.partition(values, (lo, hi))
    a, b = float(part[lo]), float(part[hi])
    return a + (b - a) * (rank - lo)


class LoopTiming:
    """Ring buffers of tick periods and compute times [s]; stats computed every STATS_EVERY ticks."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        #: Ticks in the last second (at least STATS_EVERY): the window of ``compute_p99_ms`` and ``budget_used``.
        self.second_ticks = min(STATS_WINDOW, max(STATS_EVERY, round(rate_hz)))
        self.periods = np.zeros(STATS_WINDOW)
        self.computes = np.zeros(STATS_WINDOW)
        self.n_periods = 0
        self.n_ticks = 0
        self.overruns = 0
        self.stats = LoopStats(rate_hz=rate_hz)

    def record(self, period_s: float | None, compute_s: float, overrun: bool) -> bool:
        """Store one tick's period and compute time; True when the stats were recomputed this tick."""
        if period_s is not None:
            self.periods[self.n_periods % STATS_WINDOW] = period_s
            self.n_periods += 1
        self.computes[self.n_ticks % STATS_WINDOW] = compute_s
        self.n_ticks += 1
        if overrun:
            self.overruns += 1
        if self.n_ticks % STATS_EVERY == 0 or self.n_ticks < 3:
            self.stats = self.compute()
            return True
        return False

    def last_second(self) -> np.ndarray:
        """The compute times [s] of the last second's ticks (fewer before the loop has run that long)."""
        n = min(self.n_ticks, self.second_ticks)
        end = self.n_ticks % STATS_WINDOW
        if n <= end:
            return self.computes[end - n : end]
        return np.concatenate((self.computes[STATS_WINDOW - (n - end) :], self.computes[:end]))

    def compute(self) -> LoopStats:
        n_p = min(self.n_periods, STATS_WINDOW)
        n_c = min(self.n_ticks, STATS_WINDOW)
        if n_p:
            p = self.periods[:n_p]
            mean = float(p.mean())
            p99 = _p99(p)
            jitter = float(p.std())
            achieved = 1.0 / mean if mean > 0 else 0.0
        else:
            mean = p99 = jitter = achieved = 0.0
        tick99 = _p99(self.computes[:n_c]) if n_c else 0.0
        second99 = _p99(self.last_second()) if n_c else 0.0
        return LoopStats(
            rate_hz=self.rate_hz,
            achieved_rate_hz=achieved,
            period_mean_ms=mean * 1e3,
            period_p99_ms=p99 * 1e3,
            jitter_ms=jitter * 1e3,
            tick_p99_ms=tick99 * 1e3,
            overruns=self.overruns,
            ticks=self.n_ticks,
            compute_p99_ms=second99 * 1e3,
            budget_used=second99 / self.period_s,
        )
