"""``controller.safety``'s guards on their boundaries, with the exact reasons they give (the controller
shows them as notes or latches them as faults)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller import safety
from hardware.base import ArmState, frozen_array


def _state(**changes: object) -> ArmState:
    base: dict[str, object] = {
        "t_s": 1.0,
        "q_rad": frozen_array([0.1, 0.2]),
        "dq_rad_s": frozen_array([0.0, 0.0]),
        "current_a": frozen_array([0.5, -0.5]),
        "wrench": frozen_array(np.zeros(6)),
        "enabled": True,
        "stopped": False,
    }
    base.update(changes)
    return ArmState(**base)  # type: ignore[arg-type]


def test_state_problem_names_the_bad_field() -> None:
    assert safety.state_problem(_state(), 2, True) is None
    assert safety.state_problem(_state(wrench=None), 2, False) is None
    assert safety.state_problem(_state(q_rad=np.zeros(3)), 2, True) == "q_rad has shape (3,), expected (2,)"
    assert safety.state_problem(_state(current_a=None), 2, True) == "current_a has shape (), expected (2,)"
    for name in ("q_rad", "dq_rad_s", "current_a"):
        for bad in (math.nan, math.inf):
            value = np.array([0.0, bad])
            assert safety.state_problem(_state(**{name: value}), 2, True) == f"non-finite {name}: {value}"
    assert safety.state_problem(_state(wrench=np.zeros(5)), 2, True) == "wrench has shape (5,), expected (6,)"
    w = np.array([0.0, 0.0, -math.inf, 0.0, 0.0, 0.0])
    assert safety.state_problem(_state(wrench=w), 2, False) == f"non-finite wrench: {w}"
    assert (
        safety.state_problem(_state(wrench=None), 2, True) == "force_source is 'sensor' but the arm reports no wrench"
    )
    assert safety.state_problem(_state(t_s=math.nan), 2, True) == "non-finite t_s: nan"


def test_workspace_shell_is_measured_from_the_shoulder_and_includes_its_boundaries() -> None:
    shoulder = np.array([1.0, -2.0, 0.5])
    up = np.array([0.0, 0.0, 1.0])
    ok = {"shoulder_m": shoulder, "reach_m": 0.625, "margin_m": 0.125, "min_radius_m": 0.125}
    assert safety.workspace_problem(shoulder + 0.5 * up, **ok) is None  # exactly reach - margin (exact floats)
    assert safety.workspace_problem(shoulder - 0.125 * up, **ok) is None  # exactly the folded-arm radius
    assert (
        safety.workspace_problem(shoulder + 0.5001 * up, **ok)
        == "set-point 0.5001 m from the shoulder, beyond reach 0.625 m - margin 0.125 m"
    )
    assert (
        safety.workspace_problem(shoulder + 0.1249 * up, **ok)
        == "set-point 0.1249 m from the shoulder, inside the folded-arm radius 0.125 m"
    )


def test_ik_limits_shrink_by_the_margin_but_keep_the_reference_pose() -> None:
    q_min, q_max = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    lo, hi = safety.ik_limits(np.array([0.0, 0.0]), q_min, q_max, 0.1)
    np.testing.assert_allclose(lo, [-0.9, -1.9])
    np.testing.assert_allclose(hi, [0.9, 1.9])
    lo, hi = safety.ik_limits(np.array([-0.95, 1.95]), q_min, q_max, 0.1)  # inside the margin: may stay
    np.testing.assert_allclose(lo, [-0.95, -1.9])
    np.testing.assert_allclose(hi, [0.9, 1.95])


def test_a_joint_step_is_scaled_down_with_its_direction_kept() -> None:
    q0 = np.array([0.0, 0.5])
    limit = np.array([0.25, 0.5])
    q, scale = safety.limit_joint_step(q0, np.array([0.25, 0.0]), limit)  # exactly at the limits
    np.testing.assert_array_equal(q, [0.25, 0.0])
    assert scale == 1.0
    q, scale = safety.limit_joint_step(q0, np.array([1.0, 0.25]), limit)  # joint 0 at 4x its limit
    np.testing.assert_allclose(q, [0.25, 0.4375])
    assert scale == pytest.approx(0.25)


def test_joint_limit_problem_reports_the_first_joint_beyond_tolerance() -> None:
    q_min, q_max = np.array([-1.0, -2.0, -3.0]), np.array([1.0, 2.0, 3.0])
    assert safety.joint_limit_problem(np.array([1.01, -2.01, 0.0]), q_min, q_max, 0.01) is None  # at tolerance
    assert (
        safety.joint_limit_problem(np.array([0.0, -2.02, 3.5]), q_min, q_max, 0.01)
        == "joint 1 at -2.0200 rad outside its limits [-2.0000, 2.0000] rad"
    )
    assert (
        safety.joint_limit_problem(np.array([0.0, 0.0, 3.0101]), q_min, q_max, 0.01)
        == "joint 2 at 3.0101 rad outside its limits [-3.0000, 3.0000] rad"
    )


def test_deadband_is_soft_on_the_magnitude_and_writes_into_out() -> None:
    out = np.full(3, 7.0)
    f = np.array([3.0, 0.0, 4.0])  # |F| = 5 N
    assert safety.deadband(f, 5.0, out) is out
    np.testing.assert_array_equal(out, 0.0)  # at the deadband: zero
    safety.deadband(f, 1.0, out)
    np.testing.assert_allclose(out, f * (1.0 - 1.0 / 5.0))
    safety.deadband(f, 0.0, out)
    np.testing.assert_allclose(out, f)


def test_the_guard_allows_its_tolerance_past_a_joint_limit_and_not_more() -> None:
    """The loop's set-point guard widens each joint's range by LIMIT_TOL_RAD (a set-point on the limit, plus
    float noise, is not a fault) and refuses beyond it, on either side."""
    from hardware.description import simpartner_description
    from server.control.guard import LIMIT_TOL_RAD, SetpointGuard

    desc = simpartner_description()
    guard = SetpointGuard(desc, period_s=0.001)
    lo = np.array([j.q_min_rad for j in desc.joints])
    hi = np.array([j.q_max_rad for j in desc.joints])
    idle = _state(q_rad=frozen_array((lo + hi) / 2), enabled=False)  # not enabled: no speed check
    for edge, sign in ((lo, -1.0), (hi, 1.0)):
        within = edge + sign * 0.5 * LIMIT_TOL_RAD
        assert guard.check(idle, within, None) is None, within
        beyond = edge + sign * 1.5 * LIMIT_TOL_RAD
        problem = guard.check(idle, beyond, None)
        assert problem is not None and problem[0] == "guard_joint_limit", beyond
