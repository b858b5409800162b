"""The REST contract on the real uvicorn server over the simulated arm (ephemeral port)."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader
from server_support import TOKEN, Served, serve, wait_for

from server.formats.recording import read_messages

G = 9.81


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    # deadband 0.5 N (the controller's default is 2 N, which alone would bias a 30 N sag by 6.6 %)
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), deadband_n=0.5, lease_timeout_s=30.0) as s:
        yield s


@pytest.fixture()
def lease(srv: Served) -> Iterator[str]:
    lease = srv.acquire("tester", force=True)
    srv.client.put("/api/sim/payload", json={"mass_kg": 0.0}, headers=srv.auth(lease))
    srv.client.post("/api/reset", headers=srv.auth(lease))
    yield lease
    srv.client.post("/api/disable", headers=srv.auth(lease))


def test_health_config_and_state_fields(srv: Served) -> None:
    h = srv.client.get("/api/health").json()
    assert h["status"] == "ok" and h["backend"] == "sim" and h["ticks"] > 0
    cfg = srv.client.get("/api/config").json()
    assert cfg["arm"] == "workpartner" and cfg["simulated"] and cfg["rate_hz"] == 1000.0
    assert [j["name"] for j in cfg["joints"]][:2] == ["shoulder_yaw", "shoulder_pitch"]
    assert cfg["modes"]["hold"]["stiffness_n_per_m"] == [30000.0] * 3
    assert cfg["gain_bounds"]["stiffness_n_per_m"] == [0.0, 1e5]
    st = srv.state()
    for key in ("t_s", "mode", "axis", "enabled", "stopped", "faults", "q_rad", "dq_rad_s", "current_a"):
        assert key in st
    for key in ("wrench_n", "ee_position_m", "setpoint_m"):
        assert len(st[key]) == 3
    assert set(st["gains"]) == {"stiffness_n_per_m", "damping_ns_per_m", "mass_kg"}
    assert {"rate_hz", "period_p99_ms", "overruns"} <= set(st["loop"])
    assert st["control"]["held"] in (True, False)
    assert len(st["q_rad"]) == 5
    assert 0.4 < st["ee_position_m"][0] < 0.6  # home: hand ~0.49 m forward


def test_hold_with_payload_sags_by_f_over_k(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    assert srv.client.post("/api/enable", headers=H).json()["enabled"]
    assert srv.client.put("/api/mode", json={"mode": "hold"}, headers=H).status_code == 200
    K = 5000.0
    r = srv.client.put("/api/gains", json={"stiffness_n_per_m": [K, K, K]}, headers=H)
    assert r.status_code == 200 and r.json()["gains"]["stiffness_n_per_m"] == [K, K, K]
    z0 = srv.after_sim_s(0.5)["ee_position_m"][2]
    assert srv.client.put("/api/sim/payload", json={"mass_kg": 3.11}, headers=H).status_code == 200

    def settled() -> float | None:
        a = srv.state()["ee_position_m"][2]
        b = srv.after_sim_s(0.3)["ee_position_m"][2]
        return b if abs(b - a) < 2e-5 and z0 - b > 1e-3 else None

    z1 = wait_for(settled, 8.0, poll_s=0.0)
    assert z1 is not None, "hand did not settle"
    sag = z0 - z1
    expected = 3.11 * G / K  # 6.10 mm
    assert sag == pytest.approx(expected, rel=0.05), f"sag {sag * 1e3:.3f} mm, F/K {expected * 1e3:.3f} mm"
    assert not srv.state()["faults"]


def test_validation_is_422_naming_the_field_and_changes_nothing(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    before = srv.state()
    r = srv.client.put("/api/mode", json={"mode": "dance"}, headers=H)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "mode"
    r = srv.client.put("/api/gains", json={"stiffness_n_per_m": [1, 2]}, headers=H)
    assert r.status_code == 422 and "stiffness_n_per_m" in r.json()["detail"][0]["loc"]
    r = srv.client.put("/api/gains", json={"mass_kg": [0.0, 1.0, 1.0]}, headers=H)  # below 0.1 kg
    assert r.status_code == 422 and "mass_kg" in r.json()["detail"][0]["loc"]
    r = srv.client.put("/api/mode", json={"mode": "push", "target_force_n": 1e9}, headers=H)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "target_force_n"
    r = srv.client.put("/api/sim/wall", json={"normal": [0, 0, 0]}, headers=H)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "normal"
    r = srv.client.post("/api/recordings", json={"name": "run.1"}, headers=H)  # a dot would shadow ".mcap"
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "name"
    raw = '{"force_n": [NaN, 0, 0]}'  # Python's json parser accepts NaN: the model must refuse it
    r = srv.client.put("/api/sim/external_force", content=raw, headers={**H, "Content-Type": "application/json"})
    assert r.status_code == 422 and "force_n" in r.json()["detail"][0]["loc"]
    after = srv.state()
    assert after["mode"] == before["mode"] and after["gains"] == before["gains"]


def test_stop_latches_enable_refused_reset_never_enables(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    assert srv.client.post("/api/enable", headers=H).json()["enabled"]
    st = srv.client.post("/api/stop", headers=H).json()
    assert st["stopped"] and not st["enabled"]
    r = srv.client.post("/api/enable", headers=H)
    assert r.status_code == 409 and "stopped" in r.json()["detail"]
    st = srv.client.post("/api/reset", headers=H).json()
    assert not st["stopped"] and not st["enabled"] and not st["faults"]
    assert not srv.after_sim_s(0.2)["enabled"]
    assert srv.client.post("/api/enable", headers=H).json()["enabled"]


def test_a_refusal_from_the_loop_is_a_409_with_the_loops_reason(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    assert srv.client.post("/api/stop", headers=H).json()["stopped"]
    r = srv.client.post("/api/enable", headers=H)
    assert r.status_code == 409 and r.json() == {"detail": "enable refused: the arm is stopped; reset first"}
    assert not srv.state()["enabled"]
    srv.client.post("/api/reset", headers=H)


def test_token_and_lease_are_checked_once_per_request(srv: Served, lease: str, monkeypatch: pytest.MonkeyPatch) -> None:
    hub = srv.runtime.hub
    calls = {"token": 0, "lease": 0}
    check_token, check_lease = hub._token.check, hub.lock.check

    def count_token(token: str | None) -> None:
        calls["token"] += 1
        check_token(token)

    def count_lease(lease: str | None, refresh: bool = True) -> object:
        calls["lease"] += 1
        return check_lease(lease, refresh)

    monkeypatch.setattr(hub._token, "check", count_token)
    monkeypatch.setattr(hub.lock, "check", count_lease)
    for method, path, body in (("PUT", "/api/mode", {"mode": "follow"}), ("PUT", "/api/sim/payload", {"mass_kg": 0.0})):
        calls.update(token=0, lease=0)
        assert srv.client.request(method, path, json=body, headers=srv.auth(lease)).status_code == 200
        assert calls == {"token": 1, "lease": 1}, (path, calls)
    calls.update(token=0, lease=0)
    assert srv.client.post("/api/reset", headers=srv.auth(lease)).status_code == 200
    assert calls == {"token": 1, "lease": 1}


def test_external_force_moves_the_hand_in_follow(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    srv.client.post("/api/enable", headers=H)
    srv.client.put("/api/mode", json={"mode": "follow"}, headers=H)
    x0 = srv.state()["ee_position_m"][0]
    r = srv.client.put("/api/sim/external_force", json={"force_n": [10.0, 0.0, 0.0], "duration_s": 0.5}, headers=H)
    assert r.status_code == 200
    moved = wait_for(lambda: srv.state()["ee_position_m"][0] - x0 > 0.01, 3.0)
    assert moved, "a 10 N push for 0.5 s in follow did not move the hand 1 cm"


def test_served_follow_with_the_force_from_motor_currents(tmp_path: Path) -> None:
    """`wpconsole serve --force-source current`: a 15 N push for 1 s moves the hand as with the sensor, and
    the arm stays where it was released (timed in arm time, so a stalled machine cannot fail it)."""
    with serve(recordings_dir=tmp_path, force_source="current") as s:
        H = s.auth(s.acquire("current"))
        assert s.client.post("/api/enable", headers=H).json()["enabled"]
        s.client.put("/api/mode", json={"mode": "follow"}, headers=H).raise_for_status()
        t0 = s.state()["t_s"]
        assert wait_for(lambda: s.state()["t_s"] > t0 + 0.5, 10.0)  # past the drives' 0.3 s settling
        x0 = s.state()["ee_position_m"][0]
        r = s.client.put("/api/sim/external_force", json={"force_n": [15.0, 0.0, 0.0], "duration_s": 1.0}, headers=H)
        t_push = s.state()["t_s"]
        assert r.status_code == 200 and wait_for(lambda: s.state()["t_s"] > t_push + 1.5, 10.0)
        s.client.post("/api/control/renew", headers=H)
        released = s.state()
        assert released["ee_position_m"][0] - x0 > 0.05 and not released["faults"], released
        t1 = released["t_s"]
        assert wait_for(lambda: s.state()["t_s"] > t1 + 0.5, 10.0)
        assert abs(s.state()["ee_position_m"][0] - released["ee_position_m"][0]) < 0.005


def test_lock_conflict_names_the_holder_and_forced_acquire_is_logged(
    srv: Served, caplog: pytest.LogCaptureFixture
) -> None:
    srv.acquire("alice", force=True)
    r = srv.client.post("/api/control/acquire", json={"owner": "bob"}, headers=srv.auth())
    assert r.status_code == 409 and "alice" in r.json()["detail"]
    with caplog.at_level(logging.WARNING, logger="wpconsole.server"):
        bob = srv.acquire("bob", force=True)
    assert any("alice" in m and "bob" in m for m in caplog.messages)
    assert srv.client.get("/api/control").json() == {"held": True, "owner": "bob"}
    r = srv.client.post("/api/control/release", headers=srv.auth(bob))
    assert r.status_code == 200
    assert srv.client.get("/api/control").json() == {"held": False, "owner": None}
    r = srv.client.post("/api/enable", headers=srv.auth(bob))
    assert r.status_code == 409 and "acquire" in r.json()["detail"]


def test_recording_round_trip_counts_every_tick(srv: Served, lease: str) -> None:
    H = srv.auth(lease)
    r = srv.client.post("/api/recordings", json={"name": "roundtrip"}, headers=H)
    assert r.status_code == 200
    rec_id = r.json()["id"]
    srv.client.post("/api/enable", headers=H)
    srv.client.put("/api/mode", json={"mode": "follow"}, headers=H)
    srv.after_sim_s(1.0)
    r = srv.client.post(f"/api/recordings/{rec_id}/stop", headers=H)
    info = r.json()
    assert r.status_code == 200 and not info["running"] and info["drops"] == 0
    assert info["samples"] > 500
    assert rec_id in [x["id"] for x in srv.client.get("/api/recordings").json()]
    r = srv.client.get(f"/api/recordings/{rec_id}.mcap")
    assert r.status_code == 200
    path = Path(srv.runtime.settings.recordings_dir) / "dl.mcap"
    path.write_bytes(r.content)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {c.topic: c.message_encoding for c in summary.channels.values()}
        assert topics == {
            "/state": "json",
            "/command": "json",
            "/faults": "json",
            "/events": "json",
            "/timing": "json",
        } | {
            "/tf": "json",
            "/hand_force": "json",
            "/robot_description": "json",  # Foxglove's (server.formats.foxglove)
        }
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    ticks = [m["tick"] for _, m in read_messages(path, "/state")]
    assert len(ticks) == info["samples"]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # no tick lost
    commands = [m for _, m in read_messages(path, "/command")]
    assert any(c["kind"] == "ArmCommand" and c["action"] == "enable" for c in commands)
    r = srv.client.get(f"/api/recordings/{rec_id}.csv")
    assert r.status_code == 200
    lines = r.text.strip().splitlines()
    assert len(lines) == info["samples"] + 1 and lines[0].startswith("tick,t_s,")
    assert srv.client.get("/api/recordings/nope.mcap").status_code == 404


def test_lease_expires_after_inactivity_and_the_arm_holds(tmp_path: Path) -> None:
    with serve(recordings_dir=tmp_path, lease_timeout_s=0.5) as s:
        lease = s.acquire("sleepy")
        assert s.client.post("/api/enable", headers=s.auth(lease)).json()["enabled"]
        s.client.post("/api/control/renew", headers=s.auth(lease))
        assert wait_for(lambda: not s.client.get("/api/control").json()["held"], 3.0)
        assert wait_for(lambda: not s.state()["enabled"], 2.0)
        r = s.client.post("/api/enable", headers=s.auth(lease))
        assert r.status_code == 409


def test_sim_endpoints_are_404_without_a_simulated_world(tmp_path: Path) -> None:
    with serve(recordings_dir=tmp_path, backend="ideal") as s:
        if s.runtime.hub.simulated:  # the ideal arm may carry a world; then 404 cannot be shown here
            pytest.fail("expected the ideal backend to have no simulated world")
        lease = s.acquire()
        r = s.client.put("/api/sim/payload", json={"mass_kg": 1.0}, headers=s.auth(lease))
        assert r.status_code == 404
        assert s.client.get("/api/config").json()["simulated"] is False


def test_token_only_reading_when_configured(tmp_path: Path) -> None:
    with serve(recordings_dir=tmp_path, read_requires_token=True) as s:
        assert s.client.get("/api/state").status_code == 401
        assert s.client.get("/api/state", headers={"Authorization": "Bearer nope-nope-nope"}).status_code == 401
        assert s.client.get("/api/state", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert s.client.get("/api/health").status_code == 200
