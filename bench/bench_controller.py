"""Benchmark: one Controller.step on the 5-joint WorkPartner arm (follow mode, pushed), median and p99 [us], for the
wrist sensor with its cross-check (the served default: the current-based estimate computed alongside) and for the
force from currents."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np

from controller import Controller, ControllerConfig
from controller.kinematics import workpartner_arm
from controller.types import ControlRequest, ModeCommand, Step
from hardware.ideal import IdealArm


def timed_steps_us(
    ideal: IdealArm, ctl: Controller, n: int, warmup: int, before: Callable[[int], None] | None = None
) -> tuple[np.ndarray, Step]:
    """``n`` timings [us] of ``ctl.step`` closing the loop over ``ideal`` after ``warmup`` untimed steps, and the
    last step; ``before(k)`` runs ahead of step k's read (untimed)."""
    times = np.empty(n)
    for k in range(n + warmup):
        if before is not None:
            before(k)
        state = ideal.read()
        t0 = time.perf_counter_ns()
        step = ctl.step(state, None, 0.001)
        t1 = time.perf_counter_ns()
        ideal.command(step.q_cmd_rad)
        if k >= warmup:
            times[k - warmup] = (t1 - t0) / 1000.0
    return times, step


def step_times_us(ideal: IdealArm, ctl: Controller, n: int) -> np.ndarray:
    """``n`` timings [us] of ``ctl.step`` in follow over ``ideal``, after 200 warm-up steps; a slowly turning
    15 N push keeps the set-point moving (IK work every tick)."""
    ideal.enable()
    ctl.step(ideal.read(), ControlRequest(mode=ModeCommand("follow")), 0.001)

    def push(k: int) -> None:
        a = 2 * np.pi * k / 4000
        ideal.set_external_force((15 * np.cos(a), 15 * np.sin(a), 5.0 * np.sin(2 * a)))

    return timed_steps_us(ideal, ctl, n, 200, push)[0]


def run(force_source: str, n: int = 5000) -> tuple[float, float, float]:
    arm = workpartner_arm()
    cfg = ControllerConfig(force_source=force_source, cross_check=force_source == "sensor")  # type: ignore[arg-type]
    ctl = Controller(arm, cfg)
    times = step_times_us(IdealArm(arm.description), ctl, n)
    return float(np.percentile(times, 10)), float(np.median(times)), float(np.percentile(times, 99))


if __name__ == "__main__":
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    for src in ("sensor", "current"):
        p10, med, p99 = run(src)
        print(
            f"Controller.step workpartner force_source={src}{' + cross-check' if src == 'sensor' else ''}: "
            f"median {med:.1f} us, p99 {p99:.1f} us (goal 50 / 120; p10 {p10:.1f} us)"
        )
