"""The simulator's hold and follow demos through the whole CAN path (can-sim), within 2x their tolerances:
controller -> ElmoArm -> RPDO/SYNC on a virtual bus -> emulated drives -> SimArm -> TPDOs -> ElmoArm."""

from __future__ import annotations

import math

import pytest

from server.tools.experiments.demos import THESIS_PAYLOAD_KG, run_demo


def test_hold_with_thesis_payload_through_can_sim() -> None:
    r = run_demo("hold", backend="can-sim", tolerance=2.0, progress=False)
    assert r.passed, r.report()
    expected_m = THESIS_PAYLOAD_KG * 9.81 / 40000.0  # F/K = 0.763 mm
    assert r.checks[0].limit == pytest.approx(max(0.2 * expected_m, 2e-4))
    assert math.isfinite(r.checks[0].value) and r.checks[0].value <= 2e-4


def test_follow_push_through_can_sim() -> None:
    r = run_demo("follow", backend="can-sim", tolerance=2.0, progress=False)
    moved, drift = (c.value for c in r.checks)
    assert r.passed, r.report()
    assert moved >= 0.05, r.report()  # the simulator's own bound, not only the 2x one
    assert drift <= 0.01, r.report()


def test_wrench_side_channel_only_in_can_sim() -> None:
    import numpy as np

    from hardware.description import simpartner_description
    from hardware.elmo import open_can_sim

    arm = open_can_sim(simpartner_description(), seed=3)
    try:
        arm.read()
        arm.command(arm.read().q_rad)
        s = arm.read()
        assert s.wrench is not None and s.wrench.shape == (6,)
        np.testing.assert_array_equal(s.wrench, arm.emulator.sim.read().wrench)  # type: ignore[attr-defined]
    finally:
        arm.close()
    arm = open_can_sim(simpartner_description(), ft_sensor=False)
    try:
        arm.command(arm.read().q_rad)
        assert arm.read().wrench is None
    finally:
        arm.close()


def test_velocity_comes_from_the_drives_velocity_actual_tpdo3() -> None:
    """dq is the drives' 0x606C at the SYNC instant (the sim's velocity to one count/s), not a difference
    of positions, which lags half a period: at 250 Hz the current-based force needs the instant."""
    import numpy as np

    from hardware.description import workpartner_description
    from hardware.elmo import open_can_sim

    desc = workpartner_description()
    arm = open_can_sim(desc, seed=5)
    try:
        arm.enable()
        q0 = arm.read().q_rad.copy()
        for k in range(1, 60):  # a ramp that accelerates: position differences would lag it
            arm.command(q0 + 2e-5 * k * k * np.array([1.0, -1.0, 1.0, 1.0, 1.0]))
            s = arm.read()
        truth = arm.emulator.sim.read().dq_rad_s  # type: ignore[attr-defined]
        one_count_per_s = np.array([1.0 / j.counts_per_rad for j in desc.joints])
        assert np.all(np.abs(s.dq_rad_s - truth) <= one_count_per_s), (s.dq_rad_s, truth)
        assert np.all(np.abs(truth) > 0.01)  # it was moving
    finally:
        arm.close()


#: Bounds of the force from currents through CAN, as factors on the simulator's (README): hold and adapt
#: keep them; follow's drift after release reached 8.6 mm of 5 mm (seed 5 of 0-5); push its friction band.
CAN_CURRENT_TOLERANCE = {"follow": 2.0, "hold": 1.0, "adapt": 1.0}


@pytest.mark.parametrize("demo", ["follow", "hold", "adapt", "push"])
def test_force_from_currents_through_can_sim(demo: str) -> None:
    """The momentum observer over the CAN path at 250 Hz: hold and adapt within the simulator's own bounds,
    follow within 2x (its drift), push within its friction band (``CURRENT_PUSH_TOLERANCE``, +-4 N)."""
    from server.tools.experiments.demos import CURRENT_PUSH_TOLERANCE

    tolerance = CURRENT_PUSH_TOLERANCE if demo == "push" else CAN_CURRENT_TOLERANCE[demo]
    r = run_demo(demo, backend="can-sim", force_source="current", tolerance=tolerance, progress=False)
    assert r.passed, r.report()
    if demo == "follow":
        moved, _drift = (c.value for c in r.checks)
        assert moved >= 0.05, r.report()  # the simulator's own bound for the motion
    if demo == "hold":
        assert r.checks[0].limit == pytest.approx(1e-4)  # max(10 % of F/K, 0.1 mm), not widened
