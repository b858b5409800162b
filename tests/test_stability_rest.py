"""The stability guard through REST on the simulated arm: push 20 N (push preset: D = 200 N s/m, M = 5 kg) against
a 50 000 N/m wall. Without the guard it oscillates; with it the guard acts within 0.5 s of the contact and the
force settles; its events land in the recording's /events."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from server_support import Served, serve
from test_fixtures_rest import _ticks

from controller.stability import MAX_DAMPING_SCALE
from server.formats.recording import read_messages

TARGET_N = 20.0
WALL_N_PER_M = 50_000.0


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=60.0) as s:
        yield s


def _push_at_the_wall(srv: Served, lease: str, guard: bool) -> tuple[np.ndarray, np.ndarray, list[float], dict]:  # type: ignore[type-arg]
    """(t from the push [s], contact force along +x [N], damping scale) over about 3 s of pushing, and the state's
    ``stability`` at the end (then the arm is disabled and the wall removed)."""
    h = srv.auth(lease)
    assert srv.client.put("/api/stability", json={"enabled": guard}, headers=h).json()["stability"]["enabled"] is guard
    assert srv.client.put("/api/sim/wall", json={"enabled": False}, headers=h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).json()["enabled"]
    assert srv.client.put("/api/mode", json={"mode": "hold"}, headers=h).status_code == 200
    _ticks(srv, 0.3)
    p = srv.state()["ee_position_m"]
    wall = {"point_m": [p[0] + 0.02, p[1], p[2]], "normal": [1.0, 0.0, 0.0], "stiffness_n_per_m": WALL_N_PER_M}
    assert srv.client.put("/api/sim/wall", json=wall, headers=h).status_code == 200

    def push() -> None:
        r = srv.client.put("/api/mode", json={"mode": "push", "axis": "x", "target_force_n": TARGET_N}, headers=h)
        assert r.status_code == 200 and r.json()["gains"]["damping_ns_per_m"][0] == 200.0, r.text

    ticks = _ticks(srv, 3.5, start_with=push)  # subscribed before the push: the contact is never missed
    ticks = [s for s in ticks if s.step.mode.mode == "push"]  # t = 0 at the push's first tick
    stability = srv.state()["stability"]
    assert srv.client.post("/api/disable", headers=h).status_code == 200  # a mode switch mid-oscillation could jump
    assert srv.client.put("/api/sim/wall", json={"enabled": False}, headers=h).status_code == 200
    assert not any(s.faults for s in ticks), [s.faults for s in ticks if s.faults][:1]
    t = np.array([s.t_s for s in ticks]) - ticks[0].t_s
    force = -np.array([s.step.force_n[0] for s in ticks])  # the wall pushes back along -x
    return t, force, [s.step.stability.damping_scale for s in ticks], stability


def test_without_the_guard_a_stiff_wall_oscillates(srv: Served) -> None:
    t, force, scale, _ = _push_at_the_wall(srv, srv.acquire(), guard=False)
    tail = force[t > 2.0]
    print(f"guard off, {WALL_N_PER_M:g} N/m: force p-p {np.ptp(tail):.1f} N, mean {tail.mean():.1f} N")
    assert np.ptp(tail) > 20.0  # tens of N
    assert set(scale) == {1.0}


def test_the_guard_settles_the_push_against_a_stiff_wall(srv: Served, tmp_path: Path) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    rec = srv.client.post("/api/recordings", json={"name": "guard"}, headers=h).json()["id"]
    t, force, scale, state = _push_at_the_wall(srv, lease, guard=True)
    assert srv.client.post(f"/api/recordings/{rec}/stop", headers=h).status_code == 200
    contact = float(t[np.argmax(force > 1.0)])
    active = float(t[np.argmax(np.array(scale) > 1.0)])
    tail = force[t > 2.0]
    print(
        f"guard on, {WALL_N_PER_M:g} N/m: contact at {contact:.3f} s, active {active - contact:.3f} s after it,"
        f" damping scale up to {max(scale):.2f}; force p-p {np.ptp(tail):.2f} N, mean {tail.mean():.2f} N"
    )
    assert 0.0 < active - contact <= 0.5
    assert np.ptp(tail) <= 2.0
    assert abs(tail.mean() - TARGET_N) <= 3.0
    assert 1.0 < max(scale) <= MAX_DAMPING_SCALE
    assert state["enabled"] and state["active"] and state["damping_scale"] > 1.0  # still at the wall: kept
    path = tmp_path / "guard.mcap"
    path.write_bytes(srv.client.get(f"/api/recordings/{rec}.mcap").content)
    events = [m for _, m in read_messages(path, "/events") if m["event"].startswith("stability_")]
    assert events and events[0]["event"] == "stability_active" and events[0]["damping_scale"] > 1.0, events
    assert events[-1]["event"] == "stability_relaxed" and events[-1]["damping_scale"] == 1.0, events  # disabled
    states = [m["stability"] for _, m in read_messages(path, "/state")]
    assert any(s["active"] for s in states) and max(s["damping_scale"] for s in states) == pytest.approx(max(scale))
