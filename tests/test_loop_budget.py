"""The loop says when it is short of time (issue 20): ``budget_used`` and ``compute_p99_ms`` over the last second, and
one warning naming the slowest stage when the budget stays above half the period for 5 s. Deterministic: the fake
clock of test_loop.py, whose arm's ``command`` takes a set share of the period."""

from __future__ import annotations

import numpy as np
import pytest
from test_loop import advance, make_loop

from controller.types import LoopStats
from server.control.budget import BUDGET_WARN, BUDGET_WARN_S, STAGES, BudgetWatch
from server.control.timing import STATS_EVERY, LoopTiming, _p99


def test_the_p99_is_numpys_and_the_last_second_is_the_newest_ticks() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 1000, 2000):
        x = rng.random(n)
        assert _p99(x) == pytest.approx(float(np.percentile(x, 99)), abs=1e-15)
    timing, seen = LoopTiming(1000.0), []
    for k in range(3456):  # wraps the 2000-tick ring more than once
        seen.append(float(k))
        timing.record(0.001, float(k), False)
    assert np.array_equal(timing.last_second(), np.array(seen[-1000:]))


def test_budget_used_is_the_last_seconds_compute_p99_over_the_period() -> None:
    loop, _, _, clock = make_loop(compute_s=0.0004)
    loop.paced = False  # ticked here: overruns are not the point
    advance(loop, clock, 1500)
    stats = loop.stats
    assert stats.compute_p99_ms == pytest.approx(0.4, abs=1e-9)
    assert stats.budget_used == pytest.approx(0.4, abs=1e-9)
    advance(loop, clock, 100)  # what the snapshot carries is the last recomputation
    assert loop.latest().loop.budget_used == pytest.approx(0.4, abs=1e-9)  # type: ignore[union-attr]


def test_a_loop_over_half_its_budget_for_5_s_warns_once_naming_the_slowest_stage() -> None:
    loop, arm, _, clock = make_loop(compute_s=0.0006)  # the arm's command takes 60 % of the period
    loop.paced = False
    advance(loop, clock, round(BUDGET_WARN_S * 1000) - 2 * STATS_EVERY)
    assert loop.budget.warning is None  # not yet 5 s
    advance(loop, clock, 3 * STATS_EVERY)
    warning = loop.budget.warning
    assert warning is not None and "60%" in warning and "slowest stage: command" in warning, warning
    loop.budget.warning = None  # logged (the control process's main thread does this)
    advance(loop, clock, 5000)
    assert loop.budget.warning is None  # once per episode
    arm.compute_s = 0.0001  # back within budget: the watch re-arms ...
    advance(loop, clock, 1200)
    arm.compute_s = 0.0006  # ... and a new episode warns again after 5 s
    advance(loop, clock, round(BUDGET_WARN_S * 1000) + 1200)
    assert loop.budget.warning is not None


def test_the_watch_does_not_warn_at_or_under_the_threshold() -> None:
    watch = BudgetWatch()
    at = LoopStats(rate_hz=1000.0, budget_used=BUDGET_WARN)
    for k in range(100):
        watch.stage_s[STAGES.index("controller")] += 1.0
        watch.check(at, k * 0.1)
    assert watch.warning is None
