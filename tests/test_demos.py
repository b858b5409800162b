"""The thesis' demonstration cases on the simulated arm, judged by the numbers of issue 3."""

from __future__ import annotations

import numpy as np
import pytest

from server.tools.experiments.demos import run_demo


@pytest.mark.parametrize("force_source", ["sensor", "current"])
def test_follow_moves_with_push_and_stays_where_released(force_source: str) -> None:
    r = run_demo("follow", force_source=force_source, progress=False)
    moved, drift = (c.value for c in r.checks)
    assert moved >= 0.05, r.report()
    assert drift <= 0.005, r.report()


def test_hold_sags_by_f_over_k_with_thesis_payload() -> None:
    r = run_demo("hold", progress=False)
    assert r.passed, r.report()
    # The check is |sag - F/K| <= max(10 % of F/K, 0.1 mm) with F/K = 3.11 * 9.81 / 40000 = 0.763 mm.
    assert r.checks[0].limit == pytest.approx(1e-4)


def test_adapt_along_x_moves_ten_times_more_along_x() -> None:
    r = run_demo("adapt", progress=False)
    assert r.checks[0].value >= 10.0, r.report()


def test_push_settles_to_20_newton_within_two_seconds() -> None:
    r = run_demo("push", progress=False)
    settle, overshoot, final = (c.value for c in r.checks)
    assert settle <= 2.0, r.report()
    assert overshoot < 0.20, r.report()
    assert final <= 1.0, r.report()


def test_hold_and_adapt_with_the_force_from_motor_currents() -> None:
    """The momentum observer takes the drives' tracking effort out of the current: the thesis' payload sags
    by F/K (biased low by the static friction band) and adapt still moves along its axis only."""
    hold = run_demo("hold", force_source="current", progress=False)
    assert hold.passed, hold.report()
    adapt = run_demo("adapt", force_source="current", progress=False)
    assert adapt.checks[0].value >= 10.0, adapt.report()


def test_push_with_the_force_from_motor_currents_settles_within_the_friction_band() -> None:
    r = run_demo("push", force_source="current", progress=False)
    assert r.passed, r.report()
    settle, overshoot, final = (c.value for c in r.checks)
    # The force band +-4 N holds from 1.5 s on over seeds 0-5 (measured; seed 0 settles at 0.30 s) of a 4 s trace.
    assert "+-4 N" in r.checks[0].name and r.checks[0].limit == 3.0 and settle <= 1.5, r.report()
    assert overshoot < 0.20 and final <= 3.0, r.report()


def test_simpartner_follow_and_hold() -> None:
    assert run_demo("hold", arm="simpartner", progress=False).passed
    r = run_demo("follow", arm="simpartner", progress=False)
    assert r.passed, r.report()


def test_demo_numbers_are_finite() -> None:
    r = run_demo("follow", progress=False)
    assert all(np.isfinite(c.value) for c in r.checks)
