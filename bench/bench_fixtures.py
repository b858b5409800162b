"""Benchmark: what the stability guard and the virtual fixtures cost in one Controller.step, as ratios of the
median step without them, measured in the same run (interleaved rounds: the VM is noisy)."""

from __future__ import annotations

import os

import numpy as np
from bench_controller import step_times_us

from controller import Controller, ControllerConfig
from controller.commands import MAX_FIXTURE_PLANES, FixtureBox, FixturePlane, FixturesConfig
from controller.kinematics import workpartner_arm
from hardware.ideal import IdealArm

#: Planes and a box 1 m around the hand: every tick checks all twelve half-spaces, none is violated.
FAR = FixturesConfig(
    tuple(FixturePlane((0.0, 0.0, -1.0 - 0.01 * i), (0.0, 0.0, 1.0)) for i in range(MAX_FIXTURE_PLANES)),
    FixtureBox((-2.0, -2.0, -2.0), (2.0, 2.0, 2.0)),
)


def controller(variant: str) -> Controller:
    arm = workpartner_arm()
    ctl = Controller(arm, ControllerConfig())
    ctl.set_stability(variant != "baseline")
    if variant == "guard_acting":  # the scales in the law every tick (relaxing from 4 over the run)
        ctl._guard.damping_scale = 4.0
        ctl._guard._needed = 4.0
    if variant == "fixtures":
        ctl.set_fixtures(FAR, check=False)
    return ctl


def main(rounds: int = 5, n: int = 2000) -> None:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    variants = ("baseline", "guard_watching", "guard_acting", "fixtures")
    med: dict[str, list[float]] = {v: [] for v in variants}
    for _ in range(rounds):
        for v in variants:
            ctl = controller(v)
            if v == "guard_acting":
                ctl.step = _keep_acting(ctl)  # type: ignore[method-assign]
            med[v].append(float(np.median(step_times_us(IdealArm(ctl.arm.description), ctl, n))))
    base = float(np.median(med["baseline"]))
    print(f"Controller.step baseline (guard off, no fixtures): median {base:.1f} us")
    for v in variants[1:]:
        m = float(np.median(med[v]))
        print(f"  {v:15s} median {m:.1f} us = {m / base:.3f} x baseline")


def _keep_acting(ctl: Controller):  # type: ignore[no-untyped-def]
    """``ctl.step`` with the guard's scale held at 4 (as while it acts)."""
    step = ctl.step

    def held(*args, **kwargs):  # type: ignore[no-untyped-def]
        ctl._guard.damping_scale = 4.0
        return step(*args, **kwargs)

    return held


if __name__ == "__main__":
    main()
