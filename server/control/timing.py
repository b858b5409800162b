"""The loop's timing statistics: ring buffers of tick periods and compute times, percentiles now and then."""

from __future__ import annotations

import numpy as np

from controller.types import LoopStats

#: How many periods/ticks the timing statistics look back over.
STATS_WINDOW = 2000
#: Statistics are recomputed every this many ticks (percentiles are not free).
STATS_EVERY = 100


class LoopTiming:
    """Ring buffers of tick periods and compute times [s]; stats computed every STATS_EVERY ticks."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.periods = np.zeros(STATS_WINDOW)
        self.computes = np.zeros(STATS_WINDOW)
        self.n_periods = 0
        self.n_ticks = 0
        self.overruns = 0
        self.stats = LoopStats(rate_hz=rate_hz)

    def record(self, period_s: float | None, compute_s: float, overrun: bool) -> None:
        if period_s is not None:
            self.periods[self.n_periods % STATS_WINDOW] = period_s
            self.n_periods += 1
        self.computes[self.n_ticks % STATS_WINDOW] = compute_s
        self.n_ticks += 1
        if overrun:
            self.overruns += 1
        if self.n_ticks % STATS_EVERY == 0 or self.n_ticks < 3:
            self.stats = self.compute()

    def compute(self) -> LoopStats:
        n_p = min(self.n_periods, STATS_WINDOW)
        n_c = min(self.n_ticks, STATS_WINDOW)
        if n_p:
            p = self.periods[:n_p]
            mean = float(p.mean())
            p99 = float(np.percentile(p, 99))
            jitter = float(p.std())
            achieved = 1.0 / mean if mean > 0 else 0.0
        else:
            mean = p99 = jitter = achieved = 0.0
        tick99 = float(np.percentile(self.computes[:n_c], 99)) if n_c else 0.0
        return LoopStats(
            rate_hz=self.rate_hz,
            achieved_rate_hz=achieved,
            period_mean_ms=mean * 1e3,
            period_p99_ms=p99 * 1e3,
            jitter_ms=jitter * 1e3,
            tick_p99_ms=tick99 * 1e3,
            overruns=self.overruns,
            ticks=self.n_ticks,
        )
