"""The examples (``examples/``, written with the Python client) run as a user runs them, against a real
``wpconsole serve`` on the simulated arm with the real 5 s lease: the stiffness sweep (thesis figures 4.4-4.6)
lands within 5 % of F/K, the analysis of its recording finds each stiffness from force against displacement,
and teach-and-replay replays its path within 5 mm.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from client_support import served_console
from serve_process import REPO, ServeProcess
from server_support import TOKEN

STIFFNESS_N_PER_M = (1000.0, 5000.0, 40000.0)
ROW = re.compile(r"^\| (\d+) \| ([-+\d.]+) \| ([-+\d.]+) \| ([-+\d.]+) \|", re.MULTILINE)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    yield from served_console(tmp_path_factory.mktemp("examples"))


def run_example(served: ServeProcess, name: str, *args: str) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WPCONSOLE_")}
    env |= {"WPCONSOLE_URL": served.url, "WPCONSOLE_TOKEN": TOKEN, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, str(REPO / "examples" / name), *args]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240, cwd=REPO)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def sweep(served: ServeProcess, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    out = tmp_path_factory.mktemp("sweep")
    stiffness = ",".join(f"{k:g}" for k in STIFFNESS_N_PER_M)
    stdout = run_example(served, "stiffness_sweep.py", "--stiffness", stiffness, "--out", str(out))
    m = re.search(r"recording: (\S+\.mcap)", stdout)
    assert m, stdout
    recording = Path(m.group(1))
    assert recording.parent == out and recording.is_file()
    return stdout, recording


@pytest.mark.timeout(300)
def test_the_stiffness_sweep_lands_within_5_percent_of_f_over_k(sweep: tuple[str, Path]) -> None:
    rows = [(float(k), float(sag), float(fk), float(err)) for k, sag, fk, err in ROW.findall(sweep[0])]
    assert [r[0] for r in rows] == list(STIFFNESS_N_PER_M)
    for k, sag_mm, f_over_k_mm, err_pct in rows:
        assert abs(f_over_k_mm - 3.11 * 9.81 / k * 1e3) < 1e-3
        assert abs(sag_mm / f_over_k_mm - 1.0) < 0.05, (k, sag_mm, f_over_k_mm)
        # the table prints mm to 3 decimals and the error to 1: recomputed from the printed mm, the error may be off
        # by the printed error's rounding (0.05) plus what 0.0005 mm of rounding on sag and F/K makes of it
        rounding_pct = 0.05 + 100.0 * 0.0005 * (1.0 + sag_mm / f_over_k_mm) / f_over_k_mm
        assert abs(err_pct - 100.0 * (sag_mm / f_over_k_mm - 1.0)) <= rounding_pct + 1e-9


def test_the_analysis_finds_each_stiffness_from_force_against_displacement(
    served: ServeProcess, sweep: tuple[str, Path], tmp_path: Path
) -> None:
    png = tmp_path / "force_displacement.png"
    stdout = run_example(served, "analyze_recording.py", str(sweep[1]), "--out", str(png))
    found = {float(k): float(k_est) for k, k_est, _, _ in ROW.findall(stdout)}
    assert set(found) == set(STIFFNESS_N_PER_M), stdout  # the hold preset's segment holds no load: not listed
    for k, k_est in found.items():
        assert abs(k_est / k - 1.0) < 0.05, (k, k_est)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


@pytest.mark.timeout(300)
def test_teach_and_replay_replays_the_path_within_5_mm(served: ServeProcess) -> None:
    stdout = run_example(served, "teach_and_replay.py", "--speed", "0.5")
    taught = re.search(r"taught 'three pushes' \(([0-9a-f]{8})\): (\d+) samples over ([\d.]+) s", stdout)
    assert taught and int(taught.group(2)) > 100 and float(taught.group(3)) > 1.5, stdout
    quarters = {int(q) // 25 for q in re.findall(r"^  path +(\d+) %$", stdout, re.MULTILINE)}
    assert quarters >= {0, 1, 2, 3}, stdout  # watched to the end: a line in each quarter of the path
    m = re.search(r"replayed at speed 0.5, ended in hold: farthest from the taught path ([\d.]+) mm", stdout)
    assert m, stdout
    assert 0.0 < float(m.group(1)) < 5.0
