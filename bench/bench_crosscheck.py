"""Benchmark: what the cross-check (the current-based estimate beside the sensor's) and a payload cost per
``Controller.step`` on the WorkPartner arm, median and p99 [us], as ratios to the sensor alone in the same run."""

from __future__ import annotations

import os

import numpy as np
from bench_controller import step_times_us

from controller import Controller, ControllerConfig
from controller.kinematics import workpartner_arm
from hardware.ideal import IdealArm


def run(cross_check: bool, payload_kg: float, n: int = 4000) -> tuple[float, float]:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    ctl = Controller(arm, ControllerConfig(force_source="sensor", cross_check=cross_check))
    ctl.set_payload(payload_kg)
    times = step_times_us(ideal, ctl, n)
    return float(np.median(times)), float(np.percentile(times, 99))


if __name__ == "__main__":
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    base = run(False, 0.0)
    cross = run(True, 0.0)
    both = run(True, 1.5)
    print(f"sensor alone: median {base[0]:.1f} us, p99 {base[1]:.1f} us")
    print(f"+ cross-check: median {cross[0]:.1f} us (x{cross[0] / base[0]:.2f}), p99 {cross[1]:.1f} us")
    print(f"+ cross-check + 1.5 kg payload: median {both[0]:.1f} us (x{both[0] / base[0]:.2f}), p99 {both[1]:.1f} us")
