"""Benchmark: Controller.step from motor currents on a calibrated model, against the sensor path in the same run.

The calibrated model is the description with a calibration applied (``hardware.calibration``): here the
values of a perturbed arm (``hardware.sim.perturb``, seed 2) with non-zero current offsets, so that every
calibrated code path runs (``--config calibration.toml`` uses a real one). The three variants are timed in
alternating rounds (the VM is noisy); figures are medians and p99 [us] over all rounds, and ratios to the
sensor path's.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from bench_controller import step_times_us

from controller import Controller, ControllerConfig
from controller.kinematics import ArmModel
from hardware.calibration import Calibration, JointCalibration, apply_calibration, load_calibration
from hardware.description import workpartner_description
from hardware.ideal import IdealArm
from hardware.sim.perturb import perturb_description


def demo_calibration() -> Calibration:
    true = perturb_description(workpartner_description(), 2)
    return Calibration(
        arm="workpartner",
        joints=tuple(
            JointCalibration(
                name=j.name, coulomb_nm=j.coulomb_friction_nm, viscous_nm_s_per_rad=j.viscous_friction_nm_s_per_rad,
                torque_per_amp_nm=j.torque_per_amp_nm, current_offset_a=0.01 * (i + 1),
                rotor_inertia_kg_m2=j.rotor_inertia_kg_m2,
            )
            for i, j in enumerate(true.joints)
        ),
    )  # fmt: skip


def time_steps(model: ArmModel, force_source: str, n: int) -> np.ndarray:
    ideal = IdealArm(workpartner_description())
    ctl = Controller(model, ControllerConfig(force_source=force_source))  # type: ignore[arg-type]
    return step_times_us(ideal, ctl, n)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--config", help="a calibration.toml from calibrate identify (default: a perturbed arm's)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    cal = load_calibration(args.config) if args.config else demo_calibration()
    nominal = ArmModel.from_description(workpartner_description())
    calibrated = ArmModel.from_description(apply_calibration(workpartner_description(), cal))
    variants = {
        "sensor": (nominal, "sensor"),
        "current": (nominal, "current"),
        "current calibrated": (calibrated, "current"),
    }
    samples: dict[str, list[np.ndarray]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, (model, source) in variants.items():
            samples[name].append(time_steps(model, source, args.steps))
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures inflate under load)")
    base = np.concatenate(samples["sensor"])
    base_med, base_p99 = float(np.median(base)), float(np.percentile(base, 99))
    for name, runs in samples.items():
        t = np.concatenate(runs)
        med, p99 = float(np.median(t)), float(np.percentile(t, 99))
        print(f"Controller.step {name:19s}: median {med:6.1f} us ({med / base_med:4.2f} x sensor), "
              f"p99 {p99:6.1f} us ({p99 / base_p99:4.2f} x sensor)  [goal 100 / 250 us]")  # fmt: skip


if __name__ == "__main__":
    main()
