"""Teach and replay through the real ``wpconsole serve`` (supervisor, control process, console process): the
ReplayChunk / ReplayStart / ReplayStop commands cross the iceoryx2 shared memory, the state's ``replay``
field comes back in the sample, and the MCAP ``/state`` keeps it."""

from __future__ import annotations

from pathlib import Path

from serve_process import ServeProcess, wait_until

from server.formats.recording import read_messages


def test_teach_and_replay_across_the_processes(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path, "--watchdog-s", "5", "--teach-dir", str(tmp_path / "paths"))
    try:
        lease = served.acquire()
        h = served.h(lease)
        rec_id = served.start_recording(lease, name="teach")  # enables the arm
        assert served.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
        path_id = served.client.post("/api/teach/start", json={"name": "cross"}, headers=h).json()["id"]
        body = {"force_n": [0.0, 8.0, 0.0], "duration_s": 0.6}
        assert served.client.put("/api/sim/external_force", json=body, headers=h).status_code == 200
        t0 = served.client.get("/api/state").json()["t_s"]
        wait_until(lambda: served.client.get("/api/state").json()["t_s"] > t0 + 0.8, 20.0)
        taught = served.client.post("/api/teach/stop", headers=h).json()
        assert taught["id"] == path_id and taught["samples"] > 20, taught
        r = served.client.post(f"/api/teach/{path_id}/replay", json={"speed": 2.0}, headers=h)
        st = served.client.get("/api/state").json()
        assert r.status_code == 200, (r.text, st["enabled"], st["faults"], st["stopped"], st["notes"])
        assert r.json()["mode"] == "replay" and r.json()["replay"]["id"] == path_id

        def ended() -> dict | None:  # type: ignore[type-arg]
            s = served.client.get("/api/state").json()
            return s if s["replay"] is None else None

        phases, _ = wait_until(ended, 30.0)
        assert phases and phases["mode"] == "hold" and not phases["faults"], phases
        # again, ended by POST /api/replay/stop (ReplayStop crosses too)
        r = served.client.post(f"/api/teach/{path_id}/replay", json={"speed": 0.5}, headers=h)
        assert r.status_code == 200 and r.json()["replay"]["phase"] == "approach"
        r = served.client.post("/api/replay/stop", headers=h)
        assert r.status_code == 200 and r.json()["replay"] is None, r.text
        r = served.client.post(f"/api/recordings/{rec_id}/stop", headers=h)
        assert r.status_code == 200, r.text
        mcap = tmp_path / "teach.mcap"
        mcap.write_bytes(served.client.get(f"/api/recordings/{rec_id}.mcap").content)
        states = [s for _, s in read_messages(mcap, "/state")]
        replays = [s["replay"] for s in states if s["replay"] is not None]
        assert {r["phase"] for r in replays} == {"approach", "path"} and {r["id"] for r in replays} == {path_id}
        assert all(s["mode"] == "replay" for s in states if s["replay"] is not None)
        progress = [r["progress"] for r in replays if r["phase"] == "path"]
        assert max(progress) > 0.99 and min(progress) < 0.05
    finally:
        served.kill()
    # the path survived the console: a new serve over the same directory lists it
    again = ServeProcess(tmp_path, "--watchdog-s", "5", "--teach-dir", str(tmp_path / "paths"))
    try:
        assert path_id in [p["id"] for p in again.client.get("/api/teach").json()]
        assert (tmp_path / "paths" / f"{path_id}.json").is_file()  # --teach-dir
        assert len(again.client.get(f"/api/teach/{path_id}").json()["t_s"]) == taught["samples"]
    finally:
        again.kill()
