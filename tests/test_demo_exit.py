"""``wpconsole demo`` exits 1 when a check fails or the run faulted, 0 when every check passed, 2 on bad input.

A check is made to fail with ``--tolerance`` (a factor on every bound: 0.01 asks follow to move the hand
5 m in 1 s), a fault with ``--force-limit-n`` (hold's 3.11 kg payload weighs 30.5 N, over a 20 N limit)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from server.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_a_passing_demo_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "follow", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.count("[ok  ]") == 2 and "FAIL" not in out, out


def test_a_failed_check_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "follow", "--no-progress", "--tolerance", "0.01"]) == 1
    out = capsys.readouterr().out
    assert re.search(r"\[FAIL\] hand moved along x during the 1 s push +0\.\d+ +m +\(>= 5\)", out), out
    assert "FAULT" not in out


def test_a_faulted_run_exits_1_with_the_reason() -> None:
    cmd = [sys.executable, "-m", "server.cli", "demo", "hold", "--no-progress", "--force-limit-n", "20"]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert re.search(
        r"demo hold: FAULT: the loop faulted at t = [\d.]+ s: force_limit: force 2\d\.\d N over the limit 20 N",
        r.stdout,
    ), r.stdout


def test_all_stops_at_the_first_fault(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "all", "--no-progress", "--force-limit-n", "20"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("demo follow on workpartner") and "demo hold: FAULT" in out
    assert "demo adapt" not in out and "demo push" not in out, out


@pytest.mark.parametrize(
    "args", [["--tolerance", "0"], ["--tolerance", "nan"], ["--force-limit-n", "0.5"], ["--force-limit-n", "5000"]]
)
def test_bad_demo_options_exit_2(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["demo", "follow", "--no-progress", *args])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err
