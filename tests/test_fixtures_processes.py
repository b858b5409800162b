"""Fixtures and the stability guard through the real ``wpconsole serve`` (supervisor, control process, console
process): the FixturesConfig and StabilitySetting cross the shared memory, the loop's refusal comes back as
409, ``fixture_distance_m`` and ``stability`` come back in every sample and the MCAP ``/state`` keeps them, and
the fixtures persisted in ``--settings-dir`` are what the control process starts with."""

from __future__ import annotations

from pathlib import Path

import pytest
from serve_process import ServeProcess

from server.formats.recording import read_messages


def test_fixtures_and_the_guard_across_the_processes(tmp_path: Path) -> None:
    settings = tmp_path / "settings"
    served = ServeProcess(tmp_path, "--watchdog-s", "5", "--settings-dir", str(settings))
    try:
        lease = served.acquire()
        h = served.h(lease)
        rec_id = served.start_recording(lease, name="fixtures")  # enables the arm
        p = served.client.get("/api/state").json()["ee_position_m"]
        behind = {"name": "behind", "point_m": [p[0] + 0.01, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}
        r = served.client.put("/api/fixtures", json={"planes": [behind]}, headers=h)
        assert r.status_code == 409 and "inside a forbidden region" in r.json()["detail"], r.text
        plane = {"name": "table", "point_m": [p[0] + 0.04, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}
        r = served.client.put("/api/fixtures", json={"planes": [plane]}, headers=h)
        assert r.status_code == 200, r.text
        state = served.client.get("/api/state").json()  # PUT answers after the tick that applied it
        assert state["fixture_distance_m"] == pytest.approx(0.04, abs=1e-3)
        assert state["stability"] == {"enabled": True, "active": False, "damping_scale": 1.0, "stiffness_scale": 1.0}
        r = served.client.put("/api/stability", json={"enabled": False}, headers=h)
        assert r.status_code == 200 and r.json()["stability"]["enabled"] is False, r.text
        assert served.client.put("/api/stability", json={"enabled": True}, headers=h).status_code == 200
        assert served.client.post(f"/api/recordings/{rec_id}/stop", headers=h).status_code == 200
        path = tmp_path / "fixtures.mcap"
        path.write_bytes(served.client.get(f"/api/recordings/{rec_id}.mcap").content)
        states = [s for _, s in read_messages(path, "/state")]
        assert {s["fixture_distance_m"] is None for s in states} == {True, False}
        assert {s["stability"]["enabled"] for s in states} == {True, False}
        assert (settings / "fixtures.json").is_file()
    finally:
        served.kill()
    again = ServeProcess(tmp_path, "--watchdog-s", "5", "--settings-dir", str(settings))
    try:  # a new control process starts with the persisted fixtures, the console serves their names
        assert again.client.get("/api/fixtures").json()["planes"][0]["name"] == "table"
        state = again.client.get("/api/state").json()
        assert state["fixture_distance_m"] == pytest.approx(p[0] + 0.04 - state["ee_position_m"][0], abs=1e-6)
    finally:
        again.kill()


def test_serve_refuses_a_bad_fixtures_file_with_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

    from serve_process import REPO

    (tmp_path / "fixtures.json").write_text('{"planes": [{"name": "x", "point_m": [0, 0, 0], "normal": [0, 0, 0]}]}')
    cmd = [sys.executable, "-m", "server.cli", "serve", "--no-viser", "--settings-dir", str(tmp_path)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "fixtures.json" in r.stderr and "normal must be a non-zero vector" in r.stderr, r.stderr
