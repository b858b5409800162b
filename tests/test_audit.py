"""The audit trail and the timing channel of a recording (``server.console.audit``, ``server.recorder.writer``): a
scripted session through the real REST server lists each command in ``/events`` with its owner and outcome (a refused
enable with the loop's reason, refusals at the hub with theirs, never the token), every lock operation, and
``/timing`` has exactly one entry per recorded tick."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from serve_process import ServeProcess, wait_until
from server_support import TOKEN, serve, wait_for
from websockets.sync.client import connect

from controller.commands import ArmCommand
from server.cli import main as retune_main
from server.errors import LockConflict
from server.formats.recording import read_messages


def commands(events: list[dict[str, Any]]) -> list[tuple[str, str, str]]:
    """(kind or action, owner, outcome) of each command entry, in order."""
    out = []
    for e in events:
        if e["event"] == "command":
            c = e["command"] or {}
            out.append((c.get("action", e["kind"]), e["owner"], e["outcome"]))
    return out


def ws_command(ws: Any, **msg: object) -> dict[str, Any]:
    """Send one WebSocket command and return its reply (samples in between skipped)."""
    ws.send(json.dumps(msg))
    while True:
        m = json.loads(ws.recv(timeout=5.0))
        if m.get("type") == "reply" and m.get("id") == msg.get("id"):
            return m  # type: ignore[no-any-return]


def check_timing(path: Path) -> tuple[int, list[dict[str, Any]]]:
    """/timing against /state: the same ticks, each once, none missing; returns (ticks, timing messages)."""
    state_ticks = [m["tick"] for _, m in read_messages(path, "/state")]
    timing = [m for _, m in read_messages(path, "/timing")]
    ticks = [m["tick"] for m in timing]
    assert ticks == state_ticks
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # none missing, none doubled
    assert all(m["period_s"] >= 0.0 and m["compute_s"] > 0.0 for m in timing)
    return len(ticks), timing


def test_a_scripted_session_is_audited_with_owner_and_outcome(tmp_path: Path) -> None:
    with serve(backend="sim", recordings_dir=tmp_path) as s:
        alice = s.acquire("alice", force=False)
        h = s.auth(alice)
        rec = s.client.post("/api/recordings", json={"name": "audit"}, headers=h).json()["id"]
        assert s.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
        assert s.client.put("/api/gains", json={"damping_ns_per_m": [150.0] * 3}, headers=h).status_code == 200
        assert s.client.post("/api/enable", headers=h).status_code == 200
        assert s.client.post("/api/stop", headers=s.auth()).status_code == 200  # STOP needs no lease
        refused = s.client.post("/api/enable", headers=h)
        assert refused.status_code == 409
        assert s.client.post("/api/reset", headers=h).status_code == 200
        assert s.client.put("/api/mode", json={"mode": "hold"}, headers=s.auth("not-a-lease")).status_code == 409
        wrong = {"Authorization": "Bearer wrong-token-0000", "X-Control-Lease": alice}
        assert s.client.post("/api/disable", headers=wrong).status_code == 401
        with pytest.raises(LockConflict):  # the page's command without the lease
            s.runtime.hub.send(TOKEN, None, ArmCommand("enable"))
        r = s.client.post("/api/control/acquire", json={"owner": "bob"}, headers=s.auth())
        assert r.status_code == 409
        bob = s.acquire("bob", force=True)
        assert s.client.post("/api/control/release", headers=s.auth(bob)).status_code == 200
        alice = s.acquire("alice", force=False)
        with connect(f"ws://127.0.0.1:{s.port}/api/ws?rate_hz=1") as ws:  # the WebSocket's commands too
            assert ws_command(ws, id=1, cmd="enable", token=TOKEN)["status"] == 409  # no lease
            assert ws_command(ws, id=2, cmd="disable", token=TOKEN, lease=alice)["status"] == 200
        assert s.client.post(f"/api/recordings/{rec}/stop", headers=s.auth(alice)).status_code == 200
        path = tmp_path / f"{rec}.mcap"
        events = [m for _, m in read_messages(path, "/events")]
        ticks, timing = check_timing(path)

    for e in events:
        print(e)
    median_us = sorted(m["compute_s"] for m in timing)[ticks // 2] * 1e6
    print(f"/timing: {ticks} entries, one per /state tick; compute_s median {median_us:.0f} us")
    assert commands(events) == [
        ("ControlRequest", "alice", "accepted"),  # mode
        ("ControlRequest", "alice", "accepted"),  # gains
        ("enable", "alice", "accepted"),
        ("stop", "token holder without the control lease", "accepted"),
        ("enable", "alice", "refused"),
        ("reset", "alice", "accepted"),
        ("PUT /api/mode", "api", "refused"),  # someone else's lease, at the hub
        ("POST /api/disable", "api", "refused"),  # wrong token, at the hub
        ("enable", "page", "refused"),  # the page without the lease
        ("disable", "bob", "accepted"),  # the arm holds when bob releases the lock
        ("ws enable", "api", "refused"),
        ("disable", "alice", "accepted"),
    ]
    by_outcome = [e for e in events if e["event"] == "command" and e["outcome"] == "refused"]
    assert by_outcome[0]["reason"] == refused.json()["detail"] == "enable refused: the arm is stopped; reset first"
    assert "lease" in by_outcome[1]["reason"] and by_outcome[2]["reason"] == "wrong operator token"
    assert all(TOKEN not in str(e) and "wrong-token-0000" not in str(e) for e in events)
    mode = next(e for e in events if e["event"] == "command")
    assert mode["command"]["mode"] == {"mode": "follow", "axis": "x", "target_force_n": 0.0}
    gains = [e for e in events if e["event"] == "command"][1]
    assert gains["command"]["gains_change"]["damping_ns_per_m"] == [150.0, 150.0, 150.0]
    for e in events:
        if e["event"] == "command":
            assert e["t_s"] >= 0.0 and e["wall_time_s"] > 1.7e9 and isinstance(e["tick"], int)
            assert e["loop_t_s"] is not None
    locks = [(e["event"], e["owner"], e["outcome"]) for e in events if e["event"].startswith("lock_")]
    assert locks == [
        ("lock_acquire", "bob", "refused"),
        ("lock_forced", "bob", "accepted"),
        ("lock_released", "bob", "accepted"),
        ("lock_acquired", "alice", "accepted"),
    ]
    assert "held by 'alice'" in next(e for e in events if e["event"] == "lock_acquire")["reason"]
    forced = next(e for e in events if e["event"] == "lock_forced")
    assert forced["previous_owner"] == "alice"


def test_the_audit_and_timing_through_the_real_serve_processes(tmp_path: Path) -> None:
    """The same trail through ``wpconsole serve``: commands cross to the control process, the loop's answers come
    back, and the supervisor's recorder writes the events and one /timing entry per tick it received."""
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    try:
        lease = served.acquire("carol")
        h = served.h(lease)
        rec = served.start_recording(lease, name="audit")  # enables the arm before the recording starts
        assert served.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
        push = {"force_n": [10.0, 0.0, 0.0], "duration_s": 0.3}
        assert served.client.put("/api/sim/external_force", json=push, headers=h).status_code == 200
        t0 = served.client.get("/api/state").json()["t_s"]
        wait_until(lambda: served.client.get("/api/state").json()["t_s"] > t0 + 0.6, 10.0)
        assert served.client.post("/api/stop", headers=served.h()).status_code == 200
        refused = served.client.post("/api/enable", headers=h)
        assert refused.status_code == 409
        assert served.client.post("/api/reset", headers=h).status_code == 200
        assert served.client.post("/api/disable", headers=served.h("stale")).status_code == 409
        assert served.client.post(f"/api/recordings/{rec}/stop", headers=h).status_code == 200
        path = tmp_path / "audit-copy.mcap"
        path.write_bytes(served.client.get(f"/api/recordings/{rec}.mcap").content)
    finally:
        served.kill()
    events = [m for _, m in read_messages(path, "/events")]
    assert not [e for e in events if e["event"] == "gap"]  # the timed push crosses in every sample (test_ipc_world)
    codes = {f["code"] for _, m in read_messages(path, "/faults") for f in m["faults"]}
    assert "ipc_error" not in codes, codes
    assert commands(events) == [
        ("ControlRequest", "carol", "accepted"),
        ("ExternalForce", "carol", "accepted"),
        ("stop", "token holder without the control lease", "accepted"),
        ("enable", "carol", "refused"),
        ("reset", "carol", "accepted"),
        ("POST /api/disable", "api", "refused"),
    ]
    enable = next(e for e in events if e["event"] == "command" and e["outcome"] == "refused")
    assert enable["reason"] == refused.json()["detail"] == "enable refused: the arm is stopped; reset first"
    ticks, _ = check_timing(path)
    print(f"across the processes: {len(events)} events, /timing {ticks} entries, one per /state tick")
    # the follow under the push, recorded by the supervisor, replays through the law within the bound
    assert retune_main(["retune", str(path), "--out", str(tmp_path / "retune")]) == 0
    md = (tmp_path / "retune" / "retune.md").read_text()
    rms_mm = float(re.search(r"set-point RMS error (\S+) mm", md).group(1))  # type: ignore[union-attr]
    states = [m for _, m in read_messages(path, "/state")]
    travel_mm = (max(s["setpoint_m"][0] for s in states) - min(s["setpoint_m"][0] for s in states)) * 1e3
    print(f"retune of the served recording: self-check {rms_mm} mm RMS over {travel_mm:.1f} mm of follow")
    assert rms_mm < 0.5 and travel_mm > 5.0


def test_an_expired_lease_is_audited_with_its_owner(tmp_path: Path) -> None:
    """The lease runs out (0.4 s without a request): ``lock_expired`` names its owner, and the disable the hub
    sends then is audited as that owner's command."""
    with serve(backend="sim", recordings_dir=tmp_path, lease_timeout_s=0.4) as s:
        dana = s.acquire("dana", force=False)
        rec = s.client.post("/api/recordings", json={"name": "expiry"}, headers=s.auth(dana)).json()["id"]
        assert s.client.post("/api/enable", headers=s.auth(dana)).json()["enabled"]
        assert wait_for(lambda: not s.state()["control"]["held"], 5.0)  # the lease watcher took the lock back
        erin = s.acquire("erin", force=False)
        assert s.client.post(f"/api/recordings/{rec}/stop", headers=s.auth(erin)).status_code == 200
        events = [m for _, m in read_messages(tmp_path / f"{rec}.mcap", "/events")]
    locks = [(e["event"], e["owner"]) for e in events if e["event"].startswith("lock_")]
    assert locks == [("lock_expired", "dana"), ("lock_acquired", "erin")]
    assert commands(events) == [("enable", "dana", "accepted"), ("disable", "dana", "accepted")]
