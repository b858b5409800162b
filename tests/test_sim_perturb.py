"""--sim-perturb: a simulated arm that is not its datasheet, while the controller believes the description."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hardware.backends import open_backend
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.sim.perturb import PERTURB_FRACTION, perturb_description


def _numbers(desc: object) -> np.ndarray:
    joints = desc.joints  # type: ignore[attr-defined]
    return np.array(
        [
            [j.coulomb_friction_nm, j.viscous_friction_nm_s_per_rad, j.torque_constant_nm_per_a,
             j.rotor_inertia_kg_m2, j.link.mass_kg]
            for j in joints
        ]
    )  # fmt: skip


def test_perturbation_is_seeded_and_within_30_percent() -> None:
    desc = workpartner_description()
    a, b, c = (perturb_description(desc, s) for s in (1, 1, 2))
    ratio = _numbers(a) / _numbers(desc)
    assert np.all(np.abs(ratio - 1.0) <= PERTURB_FRACTION + 1e-12)
    assert np.abs(ratio - 1.0).max() > 0.1  # it does differ
    np.testing.assert_array_equal(_numbers(a), _numbers(b))
    assert not np.array_equal(_numbers(a), _numbers(c))
    for j, jt in zip(desc.joints, a.joints, strict=True):  # geometry and gears stay
        assert (j.a_prev_m, j.gear_ratio, j.q_max_rad) == (jt.a_prev_m, jt.gear_ratio, jt.q_max_rad)
        assert jt.static_friction_nm / jt.coulomb_friction_nm == pytest.approx(
            j.static_friction_nm / j.coulomb_friction_nm
        )


def test_perturbed_sim_believes_the_description_and_reports_its_true_values() -> None:
    desc = workpartner_description()
    arm = open_backend("sim", sim_perturb=3)
    assert isinstance(arm, SimArm)
    assert arm.description == desc
    assert arm.true_description == perturb_description(desc, 3)
    # the held current is the true arm's: torque constant and masses differ, so the current does
    nominal = SimArm(desc)
    for a in (arm, nominal):
        a.enable()
        for _ in range(500):
            a.command(np.array(desc.home_q_rad))
    assert abs(arm.read().current_a[1] - nominal.read().current_a[1]) > 0.05


def test_perturbation_needs_a_simulated_backend() -> None:
    with pytest.raises(ValueError, match="sim_perturb"):
        open_backend("ideal", sim_perturb=1)
    with pytest.raises(ValueError, match="sim_perturb"):
        perturb_description(workpartner_description(), -1)


@pytest.mark.parametrize(
    "argv", [["demo", "hold", "--sim-perturb", "-1"], ["experiment", "push", "--sim-perturb", "x"]]
)
def test_cli_bad_perturb_seed_exits_2(argv: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "server.cli", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "sim-perturb" in proc.stderr


def test_serve_settings_build_a_perturbed_sim_behind_the_described_model() -> None:
    from server.inprocess import build_runtime
    from server.settings import load_settings

    runtime = build_runtime(load_settings(None, sim_perturb=4, viser=False))
    try:
        arm = runtime.arm
        assert isinstance(arm, SimArm)
        assert arm.true_description == perturb_description(workpartner_description(), 4)
        assert runtime.model.description == workpartner_description()  # the controller believes the datasheet
    finally:
        arm.close()
