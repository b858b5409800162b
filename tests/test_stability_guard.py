"""The stability guard's detector and adaptation (controller.stability) and the fixtures' geometry
(controller.fixtures) on synthetic signals: what acts, what is left alone, how it relaxes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.commands import FixtureBox, FixturePlane, FixturesConfig
from controller.fixtures import STIFFNESS_N_PER_M, Fixtures
from controller.modes import PRESETS
from controller.stability import MAX_DAMPING_SCALE, QUIET_S, RELAX_TAU_S, StabilityGuard

DT = 1e-3


def _run(guard: StabilityGuard, force: list[tuple[float, float, float]]) -> list[float]:
    out = []
    f = np.zeros(3)
    for sample in force:
        f[:] = sample
        guard.observe(f, DT)
        out.append(guard.damping_scale)
    return out


def _oscillation(hz: float, amp_n: float, seconds: float, mean_n: float = 20.0) -> list[tuple[float, float, float]]:
    return [(mean_n + amp_n * math.sin(2 * math.pi * hz * i * DT), 0.0, 0.0) for i in range(round(seconds / DT))]


def test_a_sustained_oscillation_raises_the_damping_within_bounds() -> None:
    guard = StabilityGuard(PRESETS["push"])
    scale = _run(guard, _oscillation(12.0, 10.0, 1.0))
    first = next(i for i, s in enumerate(scale) if s > 1.0)
    assert first * DT < 0.2  # four swings of a 12 Hz oscillation: 0.17 s
    assert scale[-1] == MAX_DAMPING_SCALE and guard.state.active
    assert guard.stiffness_scale == pytest.approx(0.2)


@pytest.mark.parametrize("shape", ["step", "release", "slow_wave"])
def test_pushes_and_slow_motion_are_left_alone(shape: str) -> None:
    guard = StabilityGuard(PRESETS["follow"])
    n = 2000
    if shape == "step":  # a 30 N push with some ringing (one overshoot)
        force = [(30.0 * (1 - math.exp(-i * DT / 0.02) * math.cos(i * DT * 60)), 0.0, 0.0) for i in range(n)]
    elif shape == "release":
        force = [(30.0 if i < 500 else 0.0, 0.0, 0.0) for i in range(n)]
    else:  # a person rocking the arm at 2 Hz, 15 N
        force = _oscillation(2.0, 15.0, 2.0, mean_n=0.0)
    assert set(_run(guard, force)) == {1.0}
    assert not guard.state.active


def test_it_relaxes_slowly_once_the_contact_is_gone_and_keeps_what_a_contact_needs() -> None:
    guard = StabilityGuard(PRESETS["push"])
    _run(guard, _oscillation(12.0, 10.0, 0.3))
    in_contact = _run(guard, [(20.0, 0.0, 0.0)] * 3000)  # still pushing on the wall, quiet
    assert in_contact[-1] == max(in_contact) > 1.0  # relaxes only to the scale that stopped the oscillation
    kept = in_contact[-1]
    free = _run(guard, [(0.0, 0.0, 0.0)] * round((QUIET_S + 8 * RELAX_TAU_S) / DT))
    steps = np.abs(np.diff([kept, *free]))
    assert steps.max() <= kept * DT / RELAX_TAU_S * 1.01  # never abrupt: at most the exponential's slope
    one_tau = free[round(RELAX_TAU_S / DT)]
    assert one_tau == pytest.approx(1.0 + (kept - 1.0) / math.e, rel=0.05)  # seconds, not ticks
    assert free[-1] == 1.0 and not guard.state.active


def test_off_means_off() -> None:
    guard = StabilityGuard(PRESETS["push"], enabled=False)
    assert set(_run(guard, _oscillation(12.0, 10.0, 1.0))) == {1.0}
    assert guard.state.enabled is False


def test_the_extra_damping_force_opposes_the_velocity_and_is_capped() -> None:
    gains = PRESETS["follow"]  # M = 1 kg, D = 100 N s/m
    guard = StabilityGuard(gains)
    guard.damping_scale = 4.0
    u = np.zeros(3)
    guard.add_force(np.zeros(3), np.array([0.1, 0.0, 0.0]), DT, u)
    assert u[0] == pytest.approx(-3.0 * 100.0 * 0.1)  # (s - 1) D v
    guard.damping_scale = MAX_DAMPING_SCALE
    u[:] = 0.0
    guard.add_force(np.zeros(3), np.array([0.1, 0.0, 0.0]), DT, u)
    assert u[0] == pytest.approx(-0.5 * 1.0 / DT * 0.1)  # capped: (s - 1) D dt / M <= 0.5


def test_fixture_geometry_signs_and_the_one_sided_spring() -> None:
    fx = Fixtures(
        FixturesConfig((FixturePlane((0.5, 0.0, 0.0), (-3.0, 0.0, 0.0)),), FixtureBox((0.0, -1, -1), (1.0, 1, 1)))
    )
    assert fx.distance_m(np.array([0.4, 0.0, 0.0])) == pytest.approx(0.1)
    assert fx.distance_m(np.array([0.52, 0.0, 0.0])) == pytest.approx(-0.02)
    assert fx.distance_m(np.array([-0.03, 0.0, 0.0])) == pytest.approx(-0.03)  # outside the box's x = 0 face
    u = np.zeros(3)
    fx.add_force(np.array([0.501, 0.0, 0.0]), np.zeros(3), 1.0, DT, u)
    assert u[0] == pytest.approx(-STIFFNESS_N_PER_M * 0.001)  # pushes back into the allowed side
    u[:] = 0.0
    fx.add_force(np.array([0.499, 0.0, 0.0]), np.zeros(3), 1.0, DT, u)
    assert u[0] == 0.0  # one-sided: never pulls
    v = np.array([0.2, 0.1, 0.0])
    fx.block(np.array([0.501, 0.0, 0.0]), v)
    assert v.tolist() == [0.0, 0.1, 0.0]  # the component into the plane removed, the rest kept
    v = np.array([-0.2, 0.1, 0.0])
    fx.block(np.array([0.501, 0.0, 0.0]), v)
    assert v.tolist() == [-0.2, 0.1, 0.0]  # leaving it is free
    assert Fixtures().distance_m(np.zeros(3)) is None


def test_the_page_notifies_once_when_the_guard_acts_and_once_when_it_relaxes() -> None:
    from dataclasses import replace

    from controller.types import StabilityState
    from hardware.backends import open_backend
    from server.control.build import build_loop
    from server.settings import Settings
    from web.fixtures_panel import FixturesView, stability_line

    arm = open_backend("ideal", "simpartner", 1000.0)
    try:
        snap = build_loop(Settings(realtime=False), arm).run_ticks(1)
        assert snap is not None
        view = FixturesView.__new__(FixturesView)  # the event logic only: no viser scene needed
        view._active = False
        acting = replace(snap, step=replace(snap.step, stability=StabilityState(True, True, 3.5, 0.29)))
        events = [view.stability_event(s) for s in (snap, acting, acting, snap, snap)]
        assert events == [
            None,
            ("Stability guard acting", "Oscillation detected: damping x3.50"),
            None,
            ("Stability guard relaxed", "Damping back to the gains set"),
            None,
        ]
        assert "**ACTIVE**: damping x3.50, stiffness x0.29 · no fixtures" in stability_line(acting)
    finally:
        arm.close()


@pytest.mark.parametrize(("mode", "push_n"), [("adapt", 30.0), ("push", 0.0)])
def test_the_fixtures_hold_in_other_modes_too(mode: str, push_n: float) -> None:
    """adapt (x free) pushed by 30 N, and push (20 N target along x, nothing pushing): both meet a plane 3 cm
    ahead, whatever the mode feeds the law."""
    from hardware.world import ExternalForce
    from server.tools.experiments.rig import Rig

    with Rig(progress=False) as rig:
        rig.enable()
        rig.mode("hold")
        rig.run(0.3)
        p = rig.last.step.ee_position_m.copy()
        rig.loop.submit(FixturesConfig((FixturePlane((p[0] + 0.03, p[1], p[2]), (-1.0, 0.0, 0.0)),)))
        rig.mode(mode, axis="x", target_force_n=20.0 if mode == "push" else 0.0)
        rig.set_world(ExternalForce((push_n, 0.0, 0.0), start_s=rig.sim_time_s))
        trace = rig.run(1.5)
    passed_mm = 1e3 * (float(trace.ee_position_m[:, 0].max()) - (p[0] + 0.03))
    print(f"{mode}: the hand passed the plane by {passed_mm:.2f} mm")
    assert -0.1 < passed_mm <= 2.0  # it got there, and stopped
    assert np.ptp(trace.ee_position_m[-500:, 0]) < 5e-5


def test_a_hand_found_inside_a_forbidden_region_is_pushed_out_gently() -> None:
    """Fixtures loaded at start (no set-point to check them against) with the hand 10 mm inside: at enable the
    set-point steps out at EXIT_SPEED_M_S, not at the spring's pace."""
    from controller.fixtures import EXIT_SPEED_M_S, GENTLE_DEPTH_M
    from server.tools.experiments.rig import Rig

    with Rig(progress=False) as rig:
        p = rig.last.step.ee_position_m.copy()
        plane_x = p[0] - 0.01  # allowed: x < plane_x
        rig.controller.set_fixtures(FixturesConfig((FixturePlane((plane_x, p[1], p[2]), (-1.0, 0.0, 0.0)),)), False)
        rig.enable()
        rig.mode("follow")
        trace = rig.run(1.0)
    sp = trace.setpoint_m[:, 0]
    deep = sp - plane_x > GENTLE_DEPTH_M
    speed = np.abs(np.diff(sp)) * rig.rate_hz
    print(f"out in {np.argmax(sp <= plane_x) / rig.rate_hz:.3f} s, set-point at up to {speed[deep[1:]].max():.4f} m/s")
    assert speed[deep[1:]].max() <= EXIT_SPEED_M_S * 1.001
    assert sp[-1] <= plane_x + 1e-5  # out, within 1 s
