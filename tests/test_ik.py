"""DLS IK convergence, geometric IK round trips, bounded joint steps through full stretch, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from controller.ik import solve_dls, solve_two_link
from controller.kinematics import simpartner_arm, workpartner_arm


@pytest.mark.parametrize("make_arm", [workpartner_arm, simpartner_arm])
def test_dls_random_reachable_targets_converge(make_arm) -> None:
    arm = make_arm()
    rng = np.random.default_rng(0)
    n, ok = 300, 0
    for _ in range(n):
        target = arm.position(rng.uniform(arm.q_min_rad, arm.q_max_rad))
        r = solve_dls(arm, target, arm.home_q_rad, restarts=10)
        ok += r.residual_m < 1e-5
        assert np.all(r.q >= arm.q_min_rad) and np.all(r.q <= arm.q_max_rad)
        assert r.converged == (r.residual_m < 1e-6)
    assert ok / n >= 0.99


def test_dls_warm_start_converges_in_few_iterations() -> None:
    arm = workpartner_arm()
    q0 = arm.home_q_rad
    target = arm.position(q0) + np.array([0.002, -0.001, 0.001])
    r = solve_dls(arm, target, q0)
    assert r.converged and r.iterations <= 4 and r.reason == "converged"


def test_two_link_round_trip_both_elbows() -> None:
    arm = simpartner_arm(0.3, 0.25)
    rng = np.random.default_rng(4)
    for _ in range(200):
        r_m = rng.uniform(0.06, 0.54)
        a = rng.uniform(-np.pi, np.pi)
        xy = np.array([r_m * np.cos(a), r_m * np.sin(a)])
        up, down = solve_two_link(xy, 0.3, 0.25, "up"), solve_two_link(xy, 0.3, 0.25, "down")
        assert up.reachable and down.reachable
        assert up.q[1] <= 0 <= down.q[1]
        for sol in (up, down):
            np.testing.assert_allclose(arm.position(sol.q)[:2], xy, atol=1e-12)


def test_two_link_unreachable_is_reported() -> None:
    r = solve_two_link([0.7, 0.0], 0.3, 0.3)
    assert not r.reachable and "unreachable" in r.reason
    r = solve_two_link([0.01, 0.0], 0.3, 0.2)
    assert not r.reachable


def test_tangent_path_through_full_stretch_bounded_joint_steps() -> None:
    arm = workpartner_arm()
    q = np.array(solve_dls(arm, [0.6, -0.1, 0.0], arm.home_q_rad).q)
    worst = 0.0
    for y in np.arange(-0.1, 0.1, 0.001):  # x = 0.6, z = 0: full stretch at y = 0
        r = solve_dls(arm, [0.6, y, 0.0], q)
        worst = max(worst, float(np.max(np.abs(r.q - q))))
        q = np.array(r.q)
        assert np.all(np.isfinite(q))
    assert worst <= 0.1


def test_radial_path_out_past_reach_and_back_bounded_joint_steps() -> None:
    arm = workpartner_arm()
    q = arm.home_q_rad
    worst = 0.0
    path = list(np.arange(0.45, 0.65, 0.001)) + list(np.arange(0.65, 0.45, -0.001))
    for x in path:
        r = solve_dls(arm, [x, 0.0, 0.0], q, max_iterations=10, max_motion_rad=0.1)
        worst = max(worst, float(np.max(np.abs(r.q - q))))
        q = np.array(r.q)
    assert worst <= 0.1 + 1e-12
    assert np.all(np.isfinite(q)) and np.all(q >= arm.q_min_rad) and np.all(q <= arm.q_max_rad)


def test_orientation_weight_reaches_the_wrist_orientation() -> None:
    arm = workpartner_arm()
    q_goal = np.array([0.2, 0.4, -1.0, 0.5, 0.3])
    T = arm.fk(q_goal)
    r = solve_dls(arm, T[:3, 3], arm.home_q_rad, orientation_target=T[:3, :3], orientation_weight_m_per_rad=0.1)
    assert r.converged
    np.testing.assert_allclose(arm.fk(r.q)[:3, :3], T[:3, :3], atol=1e-4)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"target_m": [np.nan, 0, 0]}, "target_m"),
        ({"q0": [0.0, 0.0]}, "q0"),
        ({"tol_m": -1.0}, "tol_m"),
        ({"damping_max": np.inf}, "damping_max"),
        ({"max_iterations": -1}, "max_iterations"),
    ],
)
def test_dls_bad_parameters_raise_naming_them(kwargs, name) -> None:
    arm = workpartner_arm()
    args = {"target_m": [0.5, 0, 0], "q0": arm.home_q_rad} | kwargs
    with pytest.raises(ValueError, match=name):
        solve_dls(arm, args.pop("target_m"), args.pop("q0"), **args)


def test_two_link_bad_elbow() -> None:
    with pytest.raises(ValueError, match="elbow"):
        solve_two_link([0.3, 0.1], 0.3, 0.3, "sideways")  # type: ignore[arg-type]
