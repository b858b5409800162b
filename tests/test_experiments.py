"""The thesis' experiments reproduced headless (issue 3), through the CLI a user runs."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from server.tools.experiments.sweep import run_sweep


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


def _spread_over_slope(rows: list[dict[str, str]], column: str, linear_from_kg: float) -> tuple[float, float]:
    """From the CSV alone: (mean trial spread / slope of the means [kg], R^2 of the means at >= linear_from_kg)."""
    loads = sorted({float(r["mass_kg"]) for r in rows})
    per = {m: [float(r[column]) for r in rows if float(r["mass_kg"]) == m] for m in loads}
    means = np.array([np.mean(per[m]) for m in loads])
    spread = float(np.mean([np.ptp(per[m]) for m in loads]))
    lin = np.array(loads) >= linear_from_kg
    x = np.array(loads)[lin]
    slope, intercept = np.polyfit(x, means[lin], 1)
    resid = means[lin] - (intercept + slope * x)
    r2 = 1.0 - float(np.sum(resid**2)) / float(np.sum((means[lin] - means[lin].mean()) ** 2))
    return spread / abs(slope), r2


def test_cli_current_vs_mass_with_trials_reproduces_figure_4_14(tmp_path: Path) -> None:
    """Thesis figure 4.14: loads under about 1 kg overlap in the active current, the means are linear above 1.3 kg."""
    argv = ["experiment", "current-vs-mass", "--trials", "4", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    with (tmp_path / "current_vs_mass.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 11 * 4 * 2
    assert {r["approach"] for r in rows} == {"up", "down"} and {r["trial"] for r in rows} == {"0", "1", "2", "3"}
    masses = [float(r["mass_kg"]) for r in rows]
    assert masses[0] == 0.0 and masses[-1] == 5.0
    smallest_kg, r2 = _spread_over_slope(rows, "current_shoulder_pitch_a", 1.3)
    assert 0.7 <= smallest_kg <= 1.8, smallest_kg
    assert r2 >= 0.99, r2
    # the approach from below holds more current than the one from above at every load (rest hysteresis)
    up = np.array([float(r["current_shoulder_pitch_a"]) for r in rows if r["approach"] == "up"])
    down = np.array([float(r["current_shoulder_pitch_a"]) for r in rows if r["approach"] == "down"])
    assert np.all(np.abs(up) > np.abs(down))
    md = (tmp_path / "current_vs_mass.md").read_text()
    assert "smallest distinguishable mass [kg]" in md and "| shoulder_pitch |" in md
    assert (tmp_path / "current_vs_mass.png").stat().st_size > 5000


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "dance"],
        ["experiment", "stiffness-sweep", "--stiffness", "-5"],
        ["experiment", "stiffness-sweep", "--stiffness", "nan"],
        ["experiment", "stiffness-sweep", "--payload-kg", "inf"],
        ["experiment", "push", "--target-n", "0"],
        ["experiment", "current-vs-mass", "--trials", "0"],
        ["experiment", "current-vs-mass", "--trials", "x"],
        ["demo", "hold", "--arm", "robonaut"],
    ],
)
def test_cli_bad_input_exits_2_with_a_message(argv: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "server.cli", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "error" in proc.stderr
