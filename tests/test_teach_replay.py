"""Teach and compliant replay through REST on the simulated arm (issue 12), real uvicorn and loop.

A path is taught in follow by three pushes (PUT /api/sim/external_force, -x, +y, +z), then replayed: at speed 1
the hand stays within 5 mm of the taught path in the path phase; at speed 0.25 with K = 1000 N/m a 10 N push
moves it off the path by about F/K and it is back within 2 mm 1 s after release. Every tick is read from the
loop's own subscription (the numbers the state stream carries).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from server_support import Served, serve, wait_for

from controller.types import Snapshot
from server.console.teach import TeachStore

PUSHES_N = ([-8.0, 0.0, 0.0], [0.0, 8.0, 0.0], [0.0, 0.0, 8.0])
PUSH_S = 0.5


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=120.0) as s:
        yield s


def _sim_time_after(srv: Served, dt_s: float) -> float:
    """Wait until the loop's time has advanced by ``dt_s`` [s] (an event: the sim clock); returns it."""
    t0 = srv.runtime.loop.latest().t_s  # type: ignore[union-attr]
    snap = wait_for(lambda: (s := srv.runtime.loop.latest()) is not None and s.t_s >= t0 + dt_s and s, 60.0, 0.005)
    assert snap, "the loop did not advance"
    return float(snap.t_s)


def _push(srv: Served, lease: str, force_n: list[float], duration_s: float) -> None:
    r = srv.client.put(
        "/api/sim/external_force", json={"force_n": force_n, "duration_s": duration_s}, headers=srv.auth(lease)
    )
    assert r.status_code == 200, r.text


def _dist_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / den, 0.0, 1.0)
    closest = a + u[:, None] * ab
    return float(np.min(np.linalg.norm(closest - p, axis=1)))


@pytest.fixture(scope="module")
def taught(srv: Served) -> tuple[str, str, np.ndarray]:
    """(lease, id, taught positions (N, 3)): a path taught in follow by three pushes."""
    lease = srv.acquire("teacher")
    h = srv.auth(lease)
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    assert srv.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
    r = srv.client.post("/api/teach/start", json={"name": "three pushes"}, headers=h)
    assert r.status_code == 200, r.text
    path_id = r.json()["id"]
    for f in PUSHES_N:
        _push(srv, lease, f, PUSH_S)
        _sim_time_after(srv, PUSH_S + 0.15)  # the push, then follow coasts to rest
    r = srv.client.post("/api/teach/stop", headers=h)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["id"] == path_id and out["duration_s"] > 3 * PUSH_S and out["samples"] > 50, out
    r = srv.client.get(f"/api/teach/{path_id}")
    assert r.status_code == 200
    pos = np.array(r.json()["position_m"])
    assert len(r.json()["t_s"]) == len(pos) == out["samples"]
    extent = pos.max(axis=0) - pos.min(axis=0)
    print(f"taught {out['samples']} samples over {out['duration_s']:.2f} s, extent {np.round(extent * 1e3, 1)} mm")
    assert np.all(extent > 0.025), extent  # it moved along all three directions
    return lease, path_id, pos


def _collect_replay(srv: Served, start: dict, timeout_s: float = 60.0) -> list[Snapshot]:  # type: ignore[type-arg]
    """Start a replay (``start``: the body) with the loop subscribed; every snapshot until it ends."""
    sub = srv.runtime.loop.subscribe()
    try:
        r = srv.client.post(start["url"], json=start["body"], headers=start["h"])
        assert r.status_code == 200, r.text
        assert r.json()["mode"] == "replay" and r.json()["replay"]["phase"] == "approach", r.json()
        snaps: list[Snapshot] = []

        def ended() -> bool:
            snaps.extend(sub.drain())
            return any(s.step.replay is not None for s in snaps) and snaps[-1].step.replay is None

        assert wait_for(ended, timeout_s), "the replay did not end"
        return snaps
    finally:
        srv.runtime.loop.unsubscribe(sub)


def test_replay_at_speed_1_stays_on_the_taught_path(srv: Served, taught: tuple[str, str, np.ndarray]) -> None:
    lease, path_id, pos = taught
    assert path_id in [p["id"] for p in srv.client.get("/api/teach").json()]
    start = {"url": f"/api/teach/{path_id}/replay", "body": {"speed": 1.0}, "h": srv.auth(lease)}
    snaps = _collect_replay(srv, start)
    path = [s for s in snaps if s.step.replay is not None and s.step.replay.phase == "path"]
    approach = [s for s in snaps if s.step.replay is not None and s.step.replay.phase == "approach"]
    assert len(path) > 1000 and len(approach) > 100, (len(path), len(approach))
    dev = np.array([_dist_to_polyline(np.asarray(s.step.ee_position_m), pos) for s in path[::5]])
    progress = [s.step.replay.progress for s in path]  # type: ignore[union-attr]
    lag = max(float(np.linalg.norm(np.asarray(s.step.ee_position_m) - s.step.anchor_m)) for s in path)
    print(
        f"speed 1: path phase {len(path)} ticks, max deviation from the taught path {dev.max() * 1e3:.2f} mm"
        f" (mean {dev.mean() * 1e3:.3f}), hand to the moving anchor at most {lag * 1e3:.2f} mm"
    )
    assert dev.max() < 0.005
    assert progress == sorted(progress) and progress[-1] > 0.99
    assert all(not s.faults for s in snaps)
    end = srv.state()
    assert end["mode"] == "hold" and end["replay"] is None and end["enabled"]
    assert np.linalg.norm(np.array(end["setpoint_m"]) - pos[-1]) < 0.002  # holds the last point


def test_a_push_moves_it_off_by_f_over_k_and_it_comes_back(srv: Served, taught: tuple[str, str, np.ndarray]) -> None:
    lease, path_id, pos = taught
    h = srv.auth(lease)
    body = {"speed": 0.25, "stiffness_n_per_m": [1000.0, 1000.0, 1000.0]}
    r = srv.client.post(f"/api/teach/{path_id}/replay", json=body, headers=h)
    assert r.status_code == 200, r.text
    assert r.json()["gains"]["stiffness_n_per_m"] == [1000.0] * 3
    assert wait_for(lambda: (s := srv.state())["replay"] and s["replay"]["phase"] == "path", 30.0)
    sub = srv.runtime.loop.subscribe()
    try:
        _push(srv, lease, [0.0, 0.0, -10.0], 1.0)
        t_release = _sim_time_after(srv, 1.0)
        _sim_time_after(srv, 1.0)
        snaps = sub.drain()
    finally:
        srv.runtime.loop.unsubscribe(sub)
    assert all(s.step.replay is not None and s.step.replay.phase == "path" for s in snaps)
    pushed = [s for s in snaps if t_release - 0.1 <= s.t_s <= t_release - 0.01]
    off = np.array([np.asarray(s.step.ee_position_m) - np.asarray(s.step.anchor_m) for s in pushed])
    back = [s for s in snaps if s.t_s >= t_release + 1.0]
    assert pushed and back
    ret = _dist_to_polyline(np.asarray(back[0].step.ee_position_m), pos)
    f_over_k = (10.0 - 0.5) / 1000.0  # the force less the controller's 0.5 N deadband, over K
    print(
        f"speed 0.25, K 1000: off the path by {-off[:, 2].mean() * 1e3:.2f} mm under 10 N"
        f" (F/K {f_over_k * 1e3:.1f} mm), {ret * 1e3:.3f} mm from it 1 s after release"
    )
    assert off[:, 2].mean() == pytest.approx(-f_over_k, rel=0.2)
    assert ret < 0.002
    r = srv.client.post("/api/replay/stop", headers=h)
    assert r.status_code == 200 and r.json()["replay"] is None and r.json()["mode"] == "hold", r.text


def test_refusals(srv: Served, taught: tuple[str, str, np.ndarray]) -> None:
    lease, path_id, _ = taught
    h = srv.auth(lease)
    r = srv.client.post("/api/teach/0badc0de/replay", json={"speed": 1.0}, headers=h)
    assert r.status_code == 404, r.text
    r = srv.client.post(f"/api/teach/{path_id}/replay", json={"speed": 0.0}, headers=h)
    assert r.status_code == 422 and "speed" in r.text, r.text
    r = srv.client.post("/api/teach/start", json={"name": "../etc"}, headers=h)
    assert r.status_code == 422 and "name" in r.text, r.text
    store = srv.runtime.teach.store
    far = store.save("00c0ffee", "too far", [0.0, 4.0, 8.0], [[0.5, 0.0, 0.05], [0.8, 0.0, 0.05], [1.0, 0.0, 0.05]])
    r = srv.client.post(f"/api/teach/{far.id}/replay", json={"speed": 1.0}, headers=h)
    assert r.status_code == 422 and "unreachable" in r.json()["detail"] and "beyond reach" in r.json()["detail"], r.text
    assert srv.state()["replay"] is None and srv.state()["mode"] != "replay"  # refused: nothing changed
    fast = store.save("00fa57ed", "fast", [0.0, 0.1], [[0.45, 0.0, 0.05], [0.45, 0.1, 0.05]])  # 1 m/s
    r = srv.client.post(f"/api/teach/{fast.id}/replay", json={"speed": 1.0}, headers=h)
    assert r.status_code == 422 and "speed limit" in r.json()["detail"], r.text
    long = store.save("0001005e", "70 s", [0.0, 70.0], [[0.45, 0.0, 0.05], [0.45, 0.01, 0.05]])
    r = srv.client.post(f"/api/teach/{long.id}/replay", json={"speed": 1.0}, headers=h)
    assert r.status_code == 413 and "at most 3001" in r.json()["detail"], r.text  # 60 s at 50 Hz
    assert srv.client.delete(f"/api/teach/{long.id}", headers=h).status_code == 200
    assert srv.client.delete(f"/api/teach/{fast.id}", headers=h).status_code == 200
    assert srv.client.get(f"/api/teach/{fast.id}").status_code == 404
    assert srv.client.delete(f"/api/teach/{fast.id}", headers=h).status_code == 404
    # the paths are files: a new store over the same directory (a restarted console) lists them
    assert {p.id for p in TeachStore(store.directory).list()} == {path_id, far.id}


def test_stop_and_disable_end_a_replay(srv: Served, taught: tuple[str, str, np.ndarray]) -> None:
    lease, path_id, _ = taught
    h = srv.auth(lease)
    r = srv.client.post(f"/api/teach/{path_id}/replay", json={"speed": 0.5}, headers=h)
    assert r.status_code == 200 and r.json()["mode"] == "replay", r.text
    assert srv.client.post("/api/stop", headers=h).status_code == 200
    s = srv.state()
    assert s["replay"] is None and s["mode"] == "hold" and s["stopped"]
    r = srv.client.post(f"/api/teach/{path_id}/replay", json={"speed": 0.5}, headers=h)
    assert r.status_code == 409 and "not enabled" in r.json()["detail"], r.text
    assert srv.client.post("/api/reset", headers=h).status_code == 200
    assert not srv.state()["enabled"]  # reset never enables, nor resumes the replay
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    assert srv.client.post(f"/api/teach/{path_id}/replay", json={"speed": 0.5}, headers=h).status_code == 200
    assert srv.client.post("/api/disable", headers=h).status_code == 200
    assert srv.state()["replay"] is None
