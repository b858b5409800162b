"""Headless closed-loop real-time factor (issue 3): the whole tick (sim read, controller step, guard,
sim command at 1 kHz with its physics sub-steps, snapshot) run unpaced through the served ControlLoop.

Prints simulated seconds per wall second for each arm and force source, and per-tick wall time.
Goal: at least 5 for the 5-joint arm at 1 kHz.
"""

from __future__ import annotations

import time

import numpy as np

from hardware.world import ExternalForce
from server.tools.experiments.rig import Rig

SIM_SECONDS = 5.0


def measure(arm: str, force_source: str) -> tuple[float, float, float]:
    with Rig(arm, "sim", force_source, progress=False) as rig:
        rig.enable()
        rig.mode("follow")
        rig.set_world(ExternalForce((5.0, 0.0, 0.0), start_s=rig.sim_time_s, duration_s=1.0))
        n = round(SIM_SECONDS * rig.rate_hz)
        ticks = np.empty(n)
        t_start = time.perf_counter()
        for i in range(n):
            t0 = time.perf_counter()
            rig.loop.tick()
            ticks[i] = time.perf_counter() - t0
        wall = time.perf_counter() - t_start
        return SIM_SECONDS / wall, float(np.median(ticks)) * 1e6, float(np.percentile(ticks, 99)) * 1e6


def main() -> None:
    print(f"headless closed loop at 1 kHz, {SIM_SECONDS:g} simulated s per case (goal: real-time factor >= 5)")
    print(f"{'arm':<12} {'force':<8} {'RTF':>6} {'tick median us':>15} {'tick p99 us':>12}")
    for arm in ("workpartner", "simpartner"):
        for source in ("sensor", "current"):
            rtf, med, p99 = measure(arm, source)
            print(f"{arm:<12} {source:<8} {rtf:6.2f} {med:15.1f} {p99:12.1f}")


if __name__ == "__main__":
    main()
