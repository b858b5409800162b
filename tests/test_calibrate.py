"""calibrate identify on perturbed simulated arms: the identified values against the sim's true ones, the
calibration loaded by --config, and force from currents on the calibrated model (issue 11)."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from hardware.calibration import Calibration, apply_calibration, load_calibration
from server.cli import main
from server.settings import load_settings
from server.tools.calibrate.identify import run_identify
from server.tools.experiments.sweep import run_sweep

#: The module's identifications take ~15 s of CPU each; the first test waits for all three (the fixture).
pytestmark = pytest.mark.timeout(600)
SEEDS = (1, 2, 3)
LOADED = ("shoulder_pitch", "elbow")  # the joints the known payload loads: k is identifiable there


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """One identification per seed (the first through the CLI), reused by every test here."""
    out = {}
    for seed in SEEDS:
        d = tmp_path_factory.mktemp(f"identify{seed}")
        if seed == SEEDS[0]:
            argv = ["calibrate", "identify", "--sim-perturb", str(seed), "--no-progress", "--out", str(d)]
            assert main(argv) == 0
        else:
            run_identify(d, sim_perturb=seed, progress=False)
        out[seed] = d
    return out


def _rows(d: Path) -> dict[str, dict[str, str]]:
    with (d / "identification.csv").open() as f:
        return {r["joint"]: r for r in csv.DictReader(f)}


@pytest.mark.parametrize("seed", SEEDS)
def test_identified_friction_and_torque_per_amp_match_the_true_arm(identified: dict[int, Path], seed: int) -> None:
    rows = _rows(identified[seed])
    for name in LOADED:
        r = rows[name]
        assert r["k_identified"] == "True"
        for value, true, tol in (
            ("coulomb_nm", "true_coulomb_nm", 0.10),
            ("torque_per_amp_nm", "true_torque_per_amp_nm", 0.10),
            ("viscous_nm_s_per_rad", "true_viscous_nm_s_per_rad", 0.25),
        ):
            ratio = float(r[value]) / float(r[true])
            assert abs(ratio - 1.0) <= tol, (seed, name, value, ratio)
        assert float(r["coulomb_se"]) < 0.05 * float(r["coulomb_nm"])  # standard errors are reported, and small


def test_what_the_data_cannot_tell_is_said(identified: dict[int, Path]) -> None:
    d = identified[SEEDS[0]]
    rows = _rows(d)
    # the yaw axis is vertical: the payload's weight never loads it, so k is the description's, not a guess
    assert rows["shoulder_yaw"]["k_identified"] == "False" and rows["shoulder_yaw"]["torque_per_amp_se"] == "nan"
    md = (d / "identification.md").read_text()
    assert "shoulder_yaw: k not identifiable" in md and "held-out samples" in md
    assert all(float(r["holdout_rms_a"]) < 0.05 for r in rows.values())  # the held-out data fit to the noise
    assert (d / "identification.png").stat().st_size > 5000 and (d / "excitation.mcap").stat().st_size > 100_000


def test_calibration_toml_is_loaded_by_serve_and_the_other_commands(identified: dict[int, Path]) -> None:
    path = identified[SEEDS[0]] / "calibration.toml"
    cal = load_calibration(path)
    settings = load_settings(path, sim_perturb=SEEDS[0], force_source="current")
    assert settings.calibration == cal and settings.sim_perturb == SEEDS[0]
    rows = _rows(identified[SEEDS[0]])
    assert [j.torque_per_amp_nm for j in cal.joints] == [float(rows[j.name]["torque_per_amp_nm"]) for j in cal.joints]
    from hardware.description import simpartner_description, workpartner_description

    desc = apply_calibration(workpartner_description(), cal)
    assert desc.joints[1].torque_per_amp_nm == pytest.approx(cal.joints[1].torque_per_amp_nm)
    assert desc.joints[1].coulomb_friction_nm == cal.joints[1].coulomb_nm
    with pytest.raises(ValueError, match="calibration is for workpartner"):
        apply_calibration(simpartner_description(), cal)


def test_a_bad_calibration_file_is_refused_with_its_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[calibration]\narm = "workpartner"\njoints = [{name = "x", coulomb_nm = -1.0, '
                   'viscous_nm_s_per_rad = 1.0, torque_per_amp_nm = 1.0}]\n')  # fmt: skip
    with pytest.raises(ValueError, match="coulomb_nm"):
        load_calibration(bad)
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "demo", "hold", "--config", str(bad)], capture_output=True, text=True,
        timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--config" in proc.stderr
    assert isinstance(Calibration.model_validate({"arm": "workpartner", "joints": []}), Calibration)


def test_current_based_stiffness_sweep_on_a_perturbed_arm_needs_the_calibration(identified: dict[int, Path]) -> None:
    """3.11 kg at K = 500, 5000, 40000 from currents on a perturbed arm: within 15 % of F/K with the calibration
    loaded (the K = 5000 point is the hold sag of the issue); without it the error is reported."""
    seed = SEEDS[1]
    cal = load_calibration(identified[seed] / "calibration.toml")
    kw = {"stiffness": (500.0, 5000.0, 40000.0), "force_source": "current", "payload_kg": 3.11, "progress": False}
    calibrated = run_sweep(identified[seed] / "sweep", sim_perturb=seed, calibration=cal, **kw)  # type: ignore[arg-type]
    nominal = run_sweep(identified[seed] / "sweep0", stiffness=(5000.0,), force_source="current", payload_kg=3.11,
                        progress=False, sim_perturb=seed)  # fmt: skip
    print(f"seed {seed}: K = 5000 sag error {nominal[0].relative_error:.1%} without the calibration, "
          f"{calibrated[1].relative_error:.1%} with it")  # fmt: skip
    for r in calibrated:
        assert r.relative_error < 0.15, (r.stiffness_n_per_m, r.position_change_m, r.expected_change_m)
    assert nominal[0].relative_error > calibrated[1].relative_error
