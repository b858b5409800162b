"""The thesis' experiments reproduced headless (issue 3), through the CLI a user runs."""

from __future__ import annotations

import csv
import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from server.cli import main
from server.experiments.sweep import run_sweep


def test_stiffness_sweep_with_sensor_force_matches_f_over_k(tmp_path: Path) -> None:
    rows = run_sweep(tmp_path, stiffness=(200.0, 1000.0, 5000.0, 20000.0, 40000.0), progress=False)
    for r in rows:
        assert r.relative_error < 0.05, (r.stiffness_n_per_m, r.position_change_m, r.expected_change_m)


def test_stiffness_sweep_with_current_force_within_15_percent_above_the_friction_band(tmp_path: Path) -> None:
    rows = run_sweep(
        tmp_path, stiffness=(500.0, 5000.0, 40000.0), force_source="current", payload_kg=3.11, progress=False
    )
    for r in rows:
        assert r.relative_error < 0.15, (r.stiffness_n_per_m, r.position_change_m, r.expected_change_m)


def test_cli_sweep_writes_csv_png_and_markdown(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["experiment", "stiffness-sweep", "--stiffness", "1000,40000", "--out", str(tmp_path), "--no-progress"])
    assert code == 0
    with (tmp_path / "stiffness_sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["stiffness_n_per_m"]) for r in rows] == [1000.0, 40000.0]
    for r in rows:
        assert {"stiffness_n_per_m", "load_force_n", "position_change_m", "force_source"} <= set(r)
        assert float(r["load_force_n"]) == pytest.approx(3.11 * 9.81)
        assert r["force_source"] == "sensor"
    assert (tmp_path / "stiffness_sweep.png").stat().st_size > 5000
    assert "| K [N/m]" in (tmp_path / "stiffness_sweep.md").read_text()
    assert "F/K" in capsys.readouterr().out


def test_cli_push_experiment(tmp_path: Path) -> None:
    assert main(["experiment", "push", "--out", str(tmp_path), "--no-progress"]) == 0
    with (tmp_path / "push.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert abs(float(rows[-1]["contact_force_n"]) - 20.0) <= 1.0
    assert (tmp_path / "push.png").exists() and (tmp_path / "push.md").exists()
    assert "+-1 N | " in (tmp_path / "push.md").read_text()


def test_cli_push_experiment_from_currents_is_judged_within_the_friction_band(tmp_path: Path) -> None:
    assert main(["experiment", "push", "--force-source", "current", "--out", str(tmp_path), "--no-progress"]) == 0
    table = (tmp_path / "push.md").read_text()
    assert "settling time to 20 N +-4 N" in table and "| NO |" not in table, table
    with (tmp_path / "push.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert abs(float(rows[-1]["contact_force_n"]) - 20.0) <= 3.0


def test_cli_current_vs_mass(tmp_path: Path) -> None:
    assert main(["experiment", "current-vs-mass", "--out", str(tmp_path), "--no-progress"]) == 0
    with (tmp_path / "current_vs_mass.csv").open() as f:
        rows = list(csv.DictReader(f))
    masses = [float(r["mass_kg"]) for r in rows]
    shoulder = [float(r["current_shoulder_pitch_a"]) for r in rows]
    assert masses[0] == 0.0 and masses[-1] == 5.0
    # Above the friction band the current grows with the load (thesis figure 4.14).
    heavy = [i for m, i in zip(masses, shoulder, strict=True) if m >= 1.5]
    assert all(abs(b) > abs(a) for a, b in itertools.pairwise(heavy))


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "dance"],
        ["experiment", "stiffness-sweep", "--stiffness", "-5"],
        ["experiment", "stiffness-sweep", "--stiffness", "nan"],
        ["experiment", "stiffness-sweep", "--payload-kg", "inf"],
        ["experiment", "push", "--target-n", "0"],
        ["demo", "hold", "--arm", "robonaut"],
    ],
)
def test_cli_bad_input_exits_2_with_a_message(argv: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "server.cli", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "error" in proc.stderr
