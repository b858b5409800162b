"""Benchmark: DLS IK on the 5-joint arm from a cold start (home pose) and a warm start (the solution of a
target 1 mm away), median microseconds and iterations; prints the convergence rate too."""

from __future__ import annotations

import time

import numpy as np

from controller.ik import solve_dls
from controller.kinematics import workpartner_arm


def main(n: int = 400) -> None:
    arm = workpartner_arm()
    rng = np.random.default_rng(7)
    cold_us, cold_it, warm_us, warm_it = [], [], [], []
    converged = 0
    for _ in range(n):
        q_true = rng.uniform(arm.q_min_rad * 0.8, arm.q_max_rad * 0.8)
        target = arm.position(q_true)
        t0 = time.perf_counter_ns()
        r = solve_dls(arm, target, arm.home_q_rad)
        cold_us.append((time.perf_counter_ns() - t0) / 1000)
        cold_it.append(r.iterations)
        converged += r.converged
        step = rng.normal(size=3)
        target2 = target + 1e-3 * step / np.linalg.norm(step)
        t0 = time.perf_counter_ns()
        r2 = solve_dls(arm, target2, q_true)
        warm_us.append((time.perf_counter_ns() - t0) / 1000)
        warm_it.append(r2.iterations)
    print(
        f"DLS cold start (home): median {np.median(cold_us):.0f} us, median {np.median(cold_it):.0f} iterations, "
        f"converged {converged / n:.1%} (no restarts)"
    )
    print(f"DLS warm start (1 mm away): median {np.median(warm_us):.0f} us, median {np.median(warm_it):.0f} iterations")


if __name__ == "__main__":
    main()
