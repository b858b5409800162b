"""Benchmark: what the cross-check (the current-based estimate beside the sensor's) and a payload cost per
``Controller.step`` on the WorkPartner arm, median and p99 [us], as ratios to the sensor alone in the same run."""

from __future__ import annotations

import os
import time

import numpy as np

from controller import Controller, ControllerConfig
from controller.kinematics import workpartner_arm
from controller.types import ControlRequest, ModeCommand
from hardware.ideal import IdealArm


def run(cross_check: bool, payload_kg: float, n: int = 4000) -> tuple[float, float]:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    ctl = Controller(arm, ControllerConfig(force_source="sensor", cross_check=cross_check))
    ctl.set_payload(payload_kg)
    ideal.enable()
    ctl.step(ideal.read(), ControlRequest(mode=ModeCommand("follow")), 0.001)
    times = np.empty(n)
    for k in range(n + 200):
        a = 2 * np.pi * k / 4000  # a slowly turning push keeps the set-point moving
        ideal.set_external_force((15 * np.cos(a), 15 * np.sin(a), 5.0 * np.sin(2 * a)))
        state = ideal.read()
        t0 = time.perf_counter_ns()
        step = ctl.step(state, None, 0.001)
        t1 = time.perf_counter_ns()
        ideal.command(step.q_cmd_rad)
        if k >= 200:
            times[k - 200] = (t1 - t0) / 1000.0
    return float(np.median(times)), float(np.percentile(times, 99))


if __name__ == "__main__":
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    base = run(False, 0.0)
    cross = run(True, 0.0)
    both = run(True, 1.5)
    print(f"sensor alone: median {base[0]:.1f} us, p99 {base[1]:.1f} us")
    print(f"+ cross-check: median {cross[0]:.1f} us (x{cross[0] / base[0]:.2f}), p99 {cross[1]:.1f} us")
    print(f"+ cross-check + 1.5 kg payload: median {both[0]:.1f} us (x{both[0] / base[0]:.2f}), p99 {both[1]:.1f} us")
