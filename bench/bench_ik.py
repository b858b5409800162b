"""Benchmark: DLS IK on the 5-joint arm from a cold start (home pose) and a warm start (the solution of a
target 1 mm away), median microseconds and iterations; prints the convergence rate too.

With roboticstoolbox-python installed (a bench-only dependency: ``pip install roboticstoolbox-python``), the same
cold-start targets also go to its ``ikine_LM`` (Levenberg-Marquardt, C++ core) on the same arm, built from the
description's modified-DH table: position only (mask x, y, z), one search from the home pose (no random
restarts, like ``solve_dls`` here), its error measure E = e^T e / 2 held to the same 1e-6 m as ``solve_dls``'s
tolerance (tol = 0.5e-12), joint limits on. The ratio of the medians is printed (goal: solve_dls <= 0.1x), for
solve_dls alone and with ``RESTARTS`` restarts (a target home does not reach is tried from other starts).
"""

from __future__ import annotations

import os
import time

import numpy as np

from controller.ik import solve_dls
from controller.kinematics import ArmModel, workpartner_arm

TOL_M = 1e-6
#: Restarts of the second cold-start run (deterministic other starts when home does not converge).
RESTARTS = 10


def targets(arm: ArmModel, n: int, seed: int = 7) -> list[tuple[np.ndarray, np.ndarray]]:
    """(target [m], the joints that reach it) for n poses drawn within 80 % of the joint limits."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q_true = rng.uniform(arm.q_min_rad * 0.8, arm.q_max_rad * 0.8)
        out.append((arm.position(q_true), q_true))
    return out


def dls(arm: ArmModel, cases: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, float]:
    rng = np.random.default_rng(11)
    cold_us, cold_it, warm_us, warm_it, restart_us = [], [], [], [], []
    converged = restarted = 0
    for target, q_true in cases:
        t0 = time.perf_counter_ns()
        r = solve_dls(arm, target, arm.home_q_rad, tol_m=TOL_M)
        cold_us.append((time.perf_counter_ns() - t0) / 1000)
        cold_it.append(r.iterations)
        converged += r.converged
        t0 = time.perf_counter_ns()
        restarted += solve_dls(arm, target, arm.home_q_rad, tol_m=TOL_M, restarts=RESTARTS).converged
        restart_us.append((time.perf_counter_ns() - t0) / 1000)
        step = rng.normal(size=3)
        target2 = target + 1e-3 * step / np.linalg.norm(step)
        t0 = time.perf_counter_ns()
        r2 = solve_dls(arm, target2, q_true, tol_m=TOL_M)
        warm_us.append((time.perf_counter_ns() - t0) / 1000)
        warm_it.append(r2.iterations)
    return {
        "cold_us": float(np.median(cold_us)),
        "cold_it": float(np.median(cold_it)),
        "converged": converged / len(cases),
        "restarted": restarted / len(cases),
        "restart_us": float(np.median(restart_us)),
        "warm_us": float(np.median(warm_us)),
        "warm_it": float(np.median(warm_it)),
    }


def ikine_lm(arm: ArmModel, cases: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, float] | None:
    """roboticstoolbox's ikine_LM on the same cold-start cases, or None when it is not installed."""
    try:
        import roboticstoolbox as rtb
        from spatialmath import SE3
    except ImportError:
        return None
    d = arm.description
    links = [
        rtb.RevoluteMDH(
            d=j.d_m, a=j.a_prev_m, alpha=j.alpha_prev_rad, offset=j.theta_offset_rad, qlim=[j.q_min_rad, j.q_max_rad]
        )
        for j in d.joints
    ]
    robot = rtb.DHRobot(links, tool=SE3(*d.tool.offset_m))
    assert np.allclose(robot.fkine(arm.home_q_rad).t, arm.position(arm.home_q_rad), atol=1e-12)  # the same arm
    mask = [1, 1, 1, 0, 0, 0]
    us, converged = [], 0
    for target, _ in cases:
        Tep = SE3(*target)
        t0 = time.perf_counter_ns()
        r = robot.ikine_LM(Tep, q0=arm.home_q_rad, mask=mask, tol=0.5 * TOL_M**2, slimit=1, joint_limits=True)
        us.append((time.perf_counter_ns() - t0) / 1000)
        converged += bool(r.success) and float(np.linalg.norm(robot.fkine(r.q).t - target)) < 1.5 * TOL_M
    return {"cold_us": float(np.median(us)), "converged": converged / len(cases)}


def main(n: int = 400) -> None:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    arm = workpartner_arm()
    cases = targets(arm, n)
    r = dls(arm, cases)
    print(
        f"DLS cold start (home): median {r['cold_us']:.0f} us, median {r['cold_it']:.0f} iterations, "
        f"converged {r['converged']:.1%} (no restarts); with restarts={RESTARTS}: converged {r['restarted']:.1%}, "
        f"median {r['restart_us']:.0f} us"
    )
    print(f"DLS warm start (1 mm away): median {r['warm_us']:.0f} us, median {r['warm_it']:.0f} iterations")
    lm = ikine_lm(arm, cases)
    if lm is None:
        print("roboticstoolbox-python not installed: no ikine_LM comparison (pip install roboticstoolbox-python)")
        return
    print(
        f"roboticstoolbox ikine_LM, same cold-start targets: median {lm['cold_us']:.0f} us, converged "
        f"{lm['converged']:.1%}; solve_dls / ikine_LM = {r['cold_us'] / lm['cold_us']:.3f}x, with restarts "
        f"{r['restart_us'] / lm['cold_us']:.3f}x (goal <= 0.1x, >= 99 % converged)"
    )


if __name__ == "__main__":
    main()
