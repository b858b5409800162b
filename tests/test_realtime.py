"""The served loop runs under SCHED_FIFO by default (priority 10, ``--rt-priority N``), under normal scheduling
with ``--no-rt``, and a priority out of 1-99 is refused with exit code 2; the control process says which it
got, and why not where the OS refused. Every other test runs its loops
with ``--no-rt`` / ``WPCONSOLE_REALTIME=false`` (tests/conftest.py says why); this one keeps the default."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from serve_process import REPO, ServeProcess, wait_until

from hardware.backends import open_backend
from server.control.build import build_loop
from server.control.process import scheduling
from server.settings import Settings

SCHED_FIFO = 1


def _policies(pid: int) -> list[tuple[int, int]]:
    """(scheduling policy, real-time priority) of each thread of ``pid``, from /proc/<pid>/task/<tid>/stat."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended meanwhile
            continue
        out.append((int(fields[38]), int(fields[37])))  # fields 41 and 40 of proc(5), from the state on
    return out


def _fifo_allowed() -> bool:
    """This machine lets a process of ours take SCHED_FIFO (root or CAP_SYS_NICE; a container may refuse)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def _loop_threads(served: ServeProcess) -> list[tuple[int, int]]:
    health, _ = wait_until(lambda: (h := served.health()) and h["control"]["ticks"] > 100 and h, 30.0)
    assert health, "the control process did not tick"
    return [p for p in _policies(health["control"]["pid"]) if p[0] == SCHED_FIFO]


def _said(served: ServeProcess) -> str:
    said, _ = wait_until(lambda: re.search(r"the control loop runs under (.*)", "".join(served.output)), 10.0)
    assert said, served.output
    return said.group(1)


def test_the_served_loop_runs_under_sched_fifo_at_the_given_priority(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path, "--rt-priority", "12", realtime=True)
    try:
        fifo = _loop_threads(served)
        said = _said(served)
    finally:
        served.kill()
    # one real-time thread, the loop's, where the OS allows it; where it refuses, the loop runs anyway, and says so
    if _fifo_allowed():
        assert fifo == [(SCHED_FIFO, 12)] and said == "SCHED_FIFO 12", (fifo, said)
    else:
        assert fifo == [] and said.startswith("normal scheduling (SCHED_FIFO 12 refused: "), (fifo, said)


def test_no_rt_runs_the_loop_under_normal_scheduling(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path)  # the tests' own setting: --no-rt
    try:
        assert _loop_threads(served) == []
        assert _said(served) == "normal scheduling (--no-rt)"
    finally:
        served.kill()


def test_a_refused_priority_is_said_with_the_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the OS refuses SCHED_FIFO (no CAP_SYS_NICE), the loop runs anyway and the reason is kept."""

    def refuse(pid: int, policy: int, param: os.sched_param) -> None:
        raise PermissionError(1, "Operation not permitted")

    arm = open_backend("ideal", "simpartner", 1000.0)
    loop = build_loop(Settings(backend="ideal", arm="simpartner", realtime=True, rt_priority=7), arm)
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    loop._set_realtime()  # what the loop's thread does first (here in this thread: refused, nothing changes)
    arm.close()
    assert scheduling(loop) == "normal scheduling (SCHED_FIFO 7 refused: [Errno 1] Operation not permitted)"


def test_a_priority_out_of_range_is_refused_with_exit_code_2(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WPCONSOLE_")}
    for bad in ("0", "100"):
        r = subprocess.run(
            [sys.executable, "-m", "server.cli", "serve", "--no-viser", "--rt-priority", bad],
            cwd=REPO,
            env=env | {"WPCONSOLE_RECORDINGS_DIR": str(tmp_path)},
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
        assert "rt_priority" in r.stderr, r.stderr
