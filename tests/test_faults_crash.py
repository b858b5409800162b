"""Crashes under ``wpconsole serve`` while recording (issue 24, points 5 and 6): a control process killed and
restarted leaves one time base in the recording (``log_time`` never goes back, the restart marked by an event,
``tick`` and ``t_s`` kept in the messages); the supervisor killed by SIGKILL leaves a file the next start repairs
(and ``wpconsole recordings repair`` does by hand) into one the standard reader opens, with every tick older than
0.25 s before the kill and a ``recovered`` event. At 100 Hz, where a 256 KiB chunk holds ~2 s of ticks: only
chunks closed by age keep the loss within 0.25 s."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader
from serve_process import REPO, ServeProcess
from server_support import wait_for

from server.recorder.repair import unfinished

RATE_HZ = 100.0


@pytest.fixture(scope="module")
def rec_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("rec")


@pytest.fixture(scope="module")
def srv(rec_dir: Path) -> Iterator[ServeProcess]:
    served = ServeProcess(rec_dir, "--watchdog-s", "5", "--rate-hz", f"{RATE_HZ:g}")
    try:
        yield served
    finally:
        served.kill()


def _samples(srv: ServeProcess, rec_id: str) -> int:
    return next(i for i in srv.client.get("/api/recordings").json() if i["id"] == rec_id)["samples"]  # type: ignore[no-any-return]


def _read(path: Path) -> list[tuple[str, int, dict]]:  # type: ignore[type-arg]
    """(topic, log_time [ns], message) in file order, through ``make_reader`` (which needs the summary)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path} has no summary"
        return [(c.topic, m.log_time, json.loads(m.data)) for _, c, m in reader.iter_messages(log_time_order=False)]


def test_a_control_restart_keeps_one_time_base(srv: ServeProcess, rec_dir: Path) -> None:
    rec_id = srv.start_recording(name="restart")
    assert wait_for(lambda: _samples(srv, rec_id) >= 100, 30.0)
    old_pid = srv.health()["control"]["pid"]  # type: ignore[index]
    os.kill(old_pid, signal.SIGKILL)
    back = wait_for(lambda: (h := srv.health()) and h["control"]["pid"] != old_pid and h["ticks"] >= 100, 60.0)
    assert back, srv.health()
    lease = srv.acquire()
    r = srv.client.post(f"/api/recordings/{rec_id}/stop", headers=srv.h(lease))
    assert r.status_code == 200, r.text
    messages = _read(rec_dir / f"{rec_id}.mcap")
    states = [(t, m) for topic, t, m in messages if topic == "/state"]
    ticks = [m["tick"] for _, m in states]
    restart = next(i for i in range(1, len(ticks)) if ticks[i] < ticks[i - 1])  # the new process counts from 1
    assert ticks[restart] <= 200 and states[restart][1]["t_s"] < states[restart - 1][1]["t_s"], "tick, t_s kept"
    for topic in ("/state", "/timing"):
        times = [t for tp, t, _ in messages if tp == topic]
        assert all(b > a for a, b in itertools.pairwise(times)), f"{topic} log_time went back"
    gap_s = (states[restart][0] - states[restart - 1][0]) / 1e9
    print(f"restart after tick {ticks[restart - 1]}: the log time goes on {gap_s:.3f} s later at tick {ticks[restart]}")
    assert gap_s > 0
    marks = [(t, m) for tp, t, m in messages if tp == "/events" and m["event"] == "arm_time_restarted"]
    assert len(marks) == 1 and marks[0][0] == states[restart][0] and marks[0][1]["tick"] == ticks[restart], marks
    assert any(m["event"] == "control_restarted" for tp, _, m in messages if tp == "/events")
    events = [t for tp, t, _ in messages if tp == "/events"]
    assert states[0][0] - 10**9 < min(events) and max(events) < states[-1][0] + 10**9  # one time base


def test_a_supervisor_killed_mid_recording_leaves_a_file_the_next_start_repairs(
    srv: ServeProcess, rec_dir: Path, tmp_path: Path
) -> None:
    lease = srv.acquire()
    assert srv.client.post("/api/reset", headers=srv.h(lease)).status_code == 200  # control_restarted, above
    rec_id = srv.start_recording(lease, name="killed")
    assert wait_for(lambda: _samples(srv, rec_id) >= 300, 60.0)
    last_tick = srv.client.get("/api/state").json()["tick"]  # the kill comes after this tick
    srv.p.send_signal(signal.SIGKILL)
    srv.p.wait(10)
    srv.kill()  # nothing left behind
    path = rec_dir / f"{rec_id}.mcap"
    assert unfinished(path)
    copy = tmp_path / "copy.mcap"
    shutil.copy(path, copy)
    cli = [sys.executable, "-m", "server.cli", "recordings", "repair"]
    r = subprocess.run([*cli, str(copy)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "repaired" in r.stdout, r.stdout + r.stderr
    (tmp_path / "bad.mcap").write_bytes(b"not a recording")
    for bad in (tmp_path / "bad.mcap", tmp_path / "missing.mcap"):
        r = subprocess.run([*cli, str(bad)], cwd=REPO, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and str(bad) in r.stderr, r.stdout + r.stderr
    again = ServeProcess(rec_dir, "--watchdog-s", "5", "--rate-hz", f"{RATE_HZ:g}")
    try:  # the next start repairs it (in the recorder, beside serving)
        assert wait_for(lambda: not unfinished(path), 60.0), "not repaired at the next start"
    finally:
        again.kill()
    for repaired in (path, copy):
        messages = _read(repaired)
        ticks = [m["tick"] for topic, _, m in messages if topic == "/state"]
        assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), "ticks missing inside the file"
        lost_s = (last_tick - ticks[-1]) / RATE_HZ
        print(f"{repaired.name}: ticks {ticks[0]}-{ticks[-1]}, the last tick seen before the kill {last_tick}")
        assert lost_s <= 0.25, f"lost {lost_s:.2f} s of ticks before the kill"
        recovered = [m for topic, _, m in messages if topic == "/events" and m["event"] == "recovered"]
        assert len(recovered) == 1 and recovered[0]["states"] == len(ticks), recovered
