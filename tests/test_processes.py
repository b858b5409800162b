"""``wpconsole serve`` as three processes: the loop survives the console, the console reports a lost loop.

Real processes throughout: the supervisor (``wpconsole serve``), the control process and the console
process, talking over iceoryx2 shared memory; SIGKILL and SIGSTOP stand in for a crash and a hang.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from serve_process import ServeProcess, fault_codes, wait_until

from server.formats.recording import read_messages


@pytest.fixture()
def served(tmp_path: Path) -> Iterator[ServeProcess]:
    p = ServeProcess(tmp_path, "--watchdog-s", "5")
    yield p
    p.kill()


@pytest.fixture()
def served_default_console_timeout(tmp_path: Path) -> Iterator[ServeProcess]:
    """The real 0.5 s ``console_lost`` timeout: the new console answers well within 5 s of a kill."""
    p = ServeProcess(tmp_path, "--watchdog-s", "5", console_timeout_s=None)
    yield p
    p.kill()


def test_the_loop_runs_in_its_own_process(served: ServeProcess) -> None:
    health = served.health()
    assert health is not None and health["status"] == "ok", health
    control_pid, console_pid = health["control"]["pid"], health["console_pid"]
    assert health["control"]["alive"] and health["control"]["ticks"] > 0
    assert len({control_pid, console_pid, served.p.pid}) == 3  # supervisor, control, console
    assert f"control pid {control_pid}, console pid {console_pid}" in "".join(served.output)


def test_console_killed_while_following_and_recording(
    served_default_console_timeout: ServeProcess, tmp_path: Path
) -> None:
    served = served_default_console_timeout
    lease = served.acquire()
    rec_id = served.start_recording(lease, name="crash")
    assert served.client.put("/api/mode", json={"mode": "follow"}, headers=served.h(lease)).status_code == 200
    r = served.client.put("/api/sim/external_force", json={"force_n": [15.0, 0, 0]}, headers=served.h(lease))
    assert r.status_code == 200, r.text
    before = served.health()
    assert before is not None
    old_console = before["console_pid"]
    os.kill(old_console, signal.SIGKILL)

    health, waited = wait_until(lambda: (h := served.health()) and h["console_pid"] != old_console and h, 10.0)
    assert health, "no new console answered"
    assert waited < 5.0, f"the new console answered after {waited:.1f} s"
    print(f"a new console answered {waited:.2f} s after the kill")
    assert health["control"]["pid"] == before["control"]["pid"]  # the same loop, still ticking
    assert health["control"]["ticks"] > before["control"]["ticks"]
    state = served.client.get("/api/state").json()
    assert "console_lost" in fault_codes(state) and not state["enabled"] and state["stopped"]
    assert state["control"]["held"] is False  # the lock starts free
    # A new operator: reset clears the fault and never enables; the recording is still running.
    lease = served.acquire("after")
    state = served.client.post("/api/reset", headers=served.h(lease)).json()
    assert state["faults"] == [] and not state["enabled"]
    recs = served.client.get("/api/recordings").json()
    assert [r["id"] for r in recs] == [rec_id] and recs[0]["running"]
    r = served.client.post(f"/api/recordings/{rec_id}/stop", headers=served.h(lease))
    assert r.status_code == 200 and not r.json()["running"], r.text
    data = served.client.get(f"/api/recordings/{rec_id}.mcap")
    assert data.status_code == 200
    path = tmp_path / "served.mcap"
    path.write_bytes(data.content)
    states = [m for _, m in read_messages(path, "/state")]
    ticks = [s["tick"] for s in states]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # every tick, across the kill
    lost_at = next(i for i, s in enumerate(states) if "console_lost" in fault_codes(s))
    assert states[lost_at - 1]["enabled"] and not states[lost_at]["enabled"]  # stopped on the tick it latched
    assert all(not s["enabled"] for s in states[lost_at:])  # nothing re-enabled by itself
    events = [m["event"] for _, m in read_messages(path, "/events")]
    assert "console_started" in events and "gap" not in events


def test_hung_console_stops_the_arm_and_is_replaced(served_default_console_timeout: ServeProcess) -> None:
    served = served_default_console_timeout
    lease = served.acquire()
    assert served.client.post("/api/enable", headers=served.h(lease)).json()["enabled"]
    old = served.health()
    assert old is not None
    os.kill(old["console_pid"], signal.SIGSTOP)  # hangs: its heartbeat stops, its port stays bound
    health, _ = wait_until(lambda: (h := served.health()) and h["console_pid"] != old["console_pid"] and h, 15.0)
    assert health, "the hung console was not replaced"
    state = served.client.get("/api/state").json()
    assert "console_lost" in fault_codes(state) and not state["enabled"]


def test_control_killed_is_reported_and_restarted_disabled(served: ServeProcess) -> None:
    lease = served.acquire()
    assert served.client.post("/api/enable", headers=served.h(lease)).json()["enabled"]
    old = served.health()
    assert old is not None
    os.kill(old["control"]["pid"], signal.SIGKILL)
    t0 = time.monotonic()
    lost, _ = wait_until(lambda: (h := served.health()) and not h["control"]["alive"] and h, 3.0, poll_s=0.01)
    assert lost, "the lost control process was not reported"
    assert time.monotonic() - t0 < 1.0
    assert lost["status"] == "control_lost"
    state = served.client.get("/api/state").json()  # a new control process needs seconds to tick
    assert "control_lost" in fault_codes(state) and not state["enabled"], state
    restarted, _ = wait_until(
        lambda: (h := served.health()) and h["control"]["alive"] and h["control"]["pid"] != old["control"]["pid"] and h,
        30.0,
    )
    assert restarted, "no new control process"
    state = served.client.get("/api/state").json()
    assert fault_codes(state) == ["control_restarted"] and not state["enabled"]
    # Enable is refused until an operator resets, and reset does not enable.
    r = served.client.post("/api/enable", headers=served.h(lease))
    assert r.status_code == 409 and "reset first" in r.json()["detail"], r.text
    state = served.client.post("/api/reset", headers=served.h(lease)).json()
    assert state["faults"] == [] and not state["enabled"]


def test_a_refusal_from_the_loop_reaches_rest_with_its_reason(served: ServeProcess) -> None:
    lease = served.acquire()
    assert served.client.post("/api/stop", headers=served.h(lease)).status_code == 200
    r = served.client.post("/api/enable", headers=served.h(lease))
    assert r.status_code == 409
    assert r.json()["detail"] == "enable refused: the arm is stopped; reset first"


def test_a_backend_that_cannot_open_ends_serve_with_1(tmp_path: Path) -> None:
    """No drives on the bus: the control process cannot start, serve says why and exits 1 (not 2: the input
    was valid)."""
    import subprocess
    import sys

    from serve_process import REPO

    cmd = [sys.executable, "-m", "server.cli", "serve", "--backend", "can", "--can-interface", "virtual"]
    cmd += ["--can-channel", f"empty{os.getpid()}", "--port", "0", "--no-viser", "--recordings-dir", str(tmp_path)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, env={**os.environ})
    assert r.returncode == 1, r.stdout + r.stderr
    assert "could not open the 'can' backend" in r.stderr and "no boot-up frame (0x701)" in r.stderr
    assert "the control process ended with code 1 before it could tick" in r.stderr


def test_a_control_process_that_keeps_dying_ends_serve(served: ServeProcess) -> None:
    pids: list[int] = []
    for _ in range(3):
        health, _ = wait_until(
            lambda: (h := served.health()) and h["control"]["alive"] and h["control"]["pid"] not in pids and h, 30.0
        )
        assert health, f"no new control process after {pids}"
        pids.append(health["control"]["pid"])
        os.kill(pids[-1], signal.SIGKILL)
    code, out = served.finish(timeout=30.0)
    assert code == 1, out
    assert "giving up: the control process ended 3 times right after its start" in out
