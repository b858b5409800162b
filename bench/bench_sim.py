"""Simulator-only speed: real-time factor and microseconds per ``SimArm.command()``.

Runs the 5-joint WorkPartner (and the 2-link SimPartner) at 1 kHz control with the default 2 sub-steps,
enabled and following a slow sinusoid, with a 3.11 kg payload; once without world contact, once with a 10 N
push on the hand (the served scenario's: J^T f in the kernel) and once with the hand spring attached (the
Python contact path), and the 4 ms CAN period (8 sub-steps). Prints one line per
case, with the real-time factor by wall clock and by this process's CPU time, and each call's median by wall
clock and by this thread's CPU time (``time.thread_time``: the CPU figures are the ones to trust on a shared,
loaded machine). Usage: ``.venv/bin/python bench/bench_sim.py [--seconds S]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from hardware.description import ArmDescription, simpartner_description, workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce, HandSpring, Payload


def run(name: str, make: Callable[[], ArmDescription], period_s: float, contact: str, seconds: float) -> None:
    arm = SimArm(make(), control_period_s=period_s)
    arm.set_world(Payload(3.11))
    arm.enable()
    q0 = arm.read().q_rad.copy()
    arm.command(q0)
    if contact == "spring":
        arm.set_world(HandSpring(target_m=tuple(arm.hand_position_m() + 0.05)))
    elif contact == "push":
        arm.set_world(ExternalForce((6.0, -6.0, 5.3)))
    ticks = round(seconds / period_s)
    targets = [q0 + 0.05 * np.sin(2.0 * np.pi * 0.5 * k * period_s) for k in range(ticks)]
    per_call = np.empty(ticks)
    cpu_call = np.empty(ticks)
    clock, thread_clock = time.perf_counter, time.thread_time
    t_start = clock()
    cpu_start = time.process_time()
    for k in range(ticks):
        c0 = thread_clock()
        t0 = clock()
        arm.command(targets[k])
        arm.read()
        per_call[k] = clock() - t0
        cpu_call[k] = thread_clock() - c0
    wall = clock() - t_start
    cpu = time.process_time() - cpu_start
    label = f"{name} {1.0 / period_s:.0f} Hz{' +' + contact if contact else ''}"
    print(
        f"{label:<24} real-time factor {seconds / wall:5.1f}x wall, {seconds / cpu:5.1f}x CPU   "
        f"command()+read(): mean {per_call.mean() * 1e6:6.1f} us, median {np.median(per_call) * 1e6:6.1f} us, "
        f"p99 {np.percentile(per_call, 99) * 1e6:6.1f} us; CPU median {np.median(cpu_call) * 1e6:6.1f} us "
        f"({arm._nsub} sub-steps)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per case")
    args = parser.parse_args()
    run("workpartner", workpartner_description, 0.001, "", args.seconds)
    run("workpartner", workpartner_description, 0.001, "push", args.seconds)
    run("workpartner", workpartner_description, 0.001, "spring", args.seconds)
    run("workpartner", workpartner_description, 0.004, "", args.seconds)
    run("simpartner", simpartner_description, 0.001, "", args.seconds)


if __name__ == "__main__":
    main()
