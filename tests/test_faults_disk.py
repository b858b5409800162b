"""A full disk under ``wpconsole serve`` (issue 24, points 1-4): whatever persists answers 507 naming the directory
and the error, nothing is applied, no temporary file is left, and the API, the loop and the file agree; the
recorder refuses a start at once and keeps serving, and a recording the disk fills ends ``failed`` with its reason,
its file readable by ``make_reader`` up to the failure. The disk is a 4 MB tmpfs this module mounts, filled by a
test and freed again; one served console for the module."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from faults_support import full, tmpfs
from mcap.reader import make_reader
from serve_process import ServeProcess, fault_codes
from server_support import wait_for

NO_SPACE = "No space left on device"


@pytest.fixture(scope="module")
def disk(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    with tmpfs(tmp_path_factory.mktemp("tmpfs")) as d:
        yield d


@pytest.fixture(scope="module")
def srv(disk: Path) -> Iterator[ServeProcess]:
    served = ServeProcess(
        disk / "rec", "--watchdog-s", "5", "--settings-dir", str(disk / "settings"), "--teach-dir", str(disk / "teach")
    )
    try:
        yield served
    finally:
        served.kill()


@pytest.fixture(scope="module")
def lease(srv: ServeProcess) -> str:
    lease = srv.acquire()
    assert srv.client.post("/api/reset", headers=srv.h(lease)).status_code == 200
    assert srv.client.post("/api/enable", headers=srv.h(lease)).json()["enabled"]
    return lease


def _plane(name: str, x_m: float) -> dict:  # type: ignore[type-arg]
    return {"name": name, "point_m": [x_m, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}


def test_fixtures_on_a_full_disk_are_refused_and_nothing_is_applied(srv: ServeProcess, disk: Path, lease: str) -> None:
    c, h, settings = srv.client, srv.h(lease), disk / "settings"
    x = c.get("/api/state").json()["ee_position_m"][0]
    r = c.put("/api/fixtures", json={"planes": [_plane("table", x + 0.05)], "box": None}, headers=h)
    assert r.status_code == 200, r.text
    before = c.get("/api/state").json()["fixture_distance_m"]
    assert before == pytest.approx(0.05, abs=2e-3)
    with full(disk):
        for body in ({"planes": [], "box": None}, {"planes": [_plane("table", x + 0.05), _plane("new", x + 0.02)]}):
            r = c.put("/api/fixtures", json=body, headers=h)
            assert r.status_code == 507, r.text
            assert str(settings) in r.json()["detail"] and NO_SPACE in r.json()["detail"], r.text
            assert [p["name"] for p in c.get("/api/fixtures").json()["planes"]] == ["table"]  # the API
            assert c.get("/api/state").json()["fixture_distance_m"] == pytest.approx(before, abs=2e-3)  # the loop
            saved = json.loads((settings / "fixtures.json").read_text())  # the file
            assert [p["name"] for p in saved["planes"]] == ["table"]
            assert sorted(p.name for p in settings.iterdir()) == ["fixtures.json"]  # no temporary left
    r = c.put("/api/fixtures", json={"planes": [], "box": None}, headers=h)
    assert r.status_code == 200, r.text
    assert c.get("/api/state").json()["fixture_distance_m"] is None
    assert json.loads((settings / "fixtures.json").read_text())["planes"] == []


def test_a_taught_path_the_disk_refuses_is_kept_until_it_can_be_saved(
    srv: ServeProcess, disk: Path, lease: str
) -> None:
    c, h, teach = srv.client, srv.h(lease), disk / "teach"
    r = c.post("/api/teach/start", json={"name": "full disk"}, headers=h)
    assert r.status_code == 200, r.text
    path_id = r.json()["id"]
    t0 = c.get("/api/state").json()["t_s"]
    assert wait_for(lambda: c.get("/api/state").json()["t_s"] > t0 + 0.3, 30.0)
    with full(disk):
        r = c.post("/api/teach/stop", headers=h)
        assert r.status_code == 507, r.text
        assert str(teach) in r.json()["detail"] and NO_SPACE in r.json()["detail"], r.text
        assert list(teach.iterdir()) == []  # no temporary left
        assert c.get("/api/teach").json() == []
        assert c.post("/api/teach/start", json={"name": "another"}, headers=h).status_code == 409  # not lost
    r = c.post("/api/teach/stop", headers=h)  # space again: the same path is saved
    assert r.status_code == 200, r.text
    assert r.json()["id"] == path_id and r.json()["samples"] >= 2
    assert [p["id"] for p in c.get("/api/teach").json()] == [path_id]
    assert sorted(p.name for p in teach.iterdir()) == [f"{path_id}.json"]


def test_a_recording_the_disk_cannot_hold_is_refused_at_once_and_the_recorder_serves_on(
    srv: ServeProcess, disk: Path, lease: str
) -> None:
    c, h, rec_dir = srv.client, srv.h(lease), disk / "rec"
    files = set(rec_dir.iterdir())
    with full(disk):
        r = c.post("/api/recordings", json={"name": "full"}, headers=h)
        assert r.status_code == 507, r.text  # not 409 'the recorder did not answer in time' after 5 s
        assert str(rec_dir) in r.json()["detail"] and NO_SPACE in r.json()["detail"], r.text
        assert set(rec_dir.iterdir()) == files  # nothing written
        assert c.get("/api/recordings").status_code == 200  # the recorder still answers
    r = c.post("/api/recordings", json={"name": "after"}, headers=h)
    assert r.status_code == 200, r.text
    rec_id = r.json()["id"]
    assert c.put("/api/mode", json={"mode": "hold"}, headers=h).status_code == 200  # an audited command
    info = wait_for(lambda: _info(srv, rec_id)["samples"] >= 100 and _info(srv, rec_id), 30.0)
    assert info, _info(srv, rec_id)
    r = c.post(f"/api/recordings/{rec_id}/stop", headers=h)
    assert r.status_code == 200 and r.json()["state"] == "stopped", r.text
    events = [m for ch, m in _messages(rec_dir / f"{rec_id}.mcap") if ch == "/events"]
    assert any(e.get("event") == "command" and e.get("kind") == "ControlRequest" for e in events), events


def test_a_disk_that_fills_mid_recording_ends_it_failed_and_readable(srv: ServeProcess, disk: Path, lease: str) -> None:
    c, h, rec_dir = srv.client, srv.h(lease), disk / "rec"
    r = c.post("/api/recordings", json={"name": "fills"}, headers=h)
    assert r.status_code == 200, r.text
    rec_id = r.json()["id"]
    assert wait_for(lambda: _info(srv, rec_id)["samples"] >= 300, 30.0), _info(srv, rec_id)
    with full(disk):
        filled_at_tick = c.get("/api/state").json()["tick"]  # every tick up to here must be in the file
        info = wait_for(lambda: (i := _info(srv, rec_id))["state"] == "failed" and i, 60.0)
        assert info, _info(srv, rec_id)
        assert not info["running"] and NO_SPACE in info["reason"] and str(rec_dir) in info["reason"], info
        r = c.post(f"/api/recordings/{rec_id}/stop", headers=h)
        assert r.status_code == 200 and r.json()["state"] == "failed" and not r.json()["running"], r.text
        state = srv.client.get("/api/state").json()
        assert state["enabled"] and fault_codes(state) == [] and state["tick"] > filled_at_tick  # the loop goes on
    messages = _messages(rec_dir / f"{rec_id}.mcap")  # make_reader: the summary is there
    ticks = [m["tick"] for ch, m in messages if ch == "/state"]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), "ticks missing inside the file"
    print(f"the disk filled at tick {filled_at_tick}; the failed file ends at tick {ticks[-1]}")
    assert ticks[-1] >= filled_at_tick - 250  # every tick up to the failure, less at most 0.25 s (1 kHz)
    failed = [m for ch, m in messages if ch == "/events" and m.get("event") == "recording_failed"]
    assert failed and NO_SPACE in failed[0]["reason"], failed
    r = c.post("/api/recordings", json={"name": "freed"}, headers=h)  # space freed: a new recording works
    assert r.status_code == 200, r.text
    new_id = r.json()["id"]
    assert wait_for(lambda: _info(srv, new_id)["samples"] >= 100, 30.0)
    r = c.post(f"/api/recordings/{new_id}/stop", headers=h)
    assert r.status_code == 200 and r.json()["state"] == "stopped", r.text
    assert any(ch == "/state" for ch, _ in _messages(rec_dir / f"{new_id}.mcap"))


def _info(srv: ServeProcess, rec_id: str) -> dict:  # type: ignore[type-arg]
    return next(i for i in srv.client.get("/api/recordings").json() if i["id"] == rec_id)  # type: ignore[no-any-return]


def _messages(path: Path) -> list[tuple[str, dict]]:  # type: ignore[type-arg]
    """(topic, message) of every message through the standard seeking reader (it needs the file's summary)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path} has no summary"
        return [(ch.topic, json.loads(m.data)) for _, ch, m in reader.iter_messages(log_time_order=False)]
