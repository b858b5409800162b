"""The payload, the re-bias and both force estimates through the real ``wpconsole serve`` (supervisor, control
process, console process): every new command and state field crosses the iceoryx2 shared memory, and the
MCAP ``/state`` keeps the new fields."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from serve_process import ServeProcess, wait_until

from server.formats.recording import read_messages


def test_payload_and_both_estimates_across_the_processes(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    try:
        lease = served.acquire()
        h = served.h(lease)
        rec_id = served.start_recording(lease, name="payload")  # enables the arm
        assert served.client.put("/api/sim/payload", json={"mass_kg": 1.5}, headers=h).status_code == 200
        t0 = served.client.get("/api/state").json()["t_s"]
        wait_until(lambda: served.client.get("/api/state").json()["t_s"] > t0 + 0.3, 10.0)
        r = served.client.post("/api/payload/identify", headers=h)
        assert r.status_code == 200, (r.text, served.client.get("/api/state").json()["faults"], served.output[-20:])
        est = r.json()
        print("identified across the processes:", est)
        assert est["sensor_mass_kg"] == pytest.approx(1.5, rel=0.10) and est["mass_kg"] == est["sensor_mass_kg"]
        state = served.client.get("/api/state").json()
        assert state["payload_kg"] == est["mass_kg"]  # the PayloadConfig crossed, and back in the sample
        assert len(state["force_current_n"]) == 3 and len(state["force_difference_n"]) == 3
        assert state["force_drift"] is False
        # a 3 kg payload configured with 1.5 kg held: the control process refuses enable, REST says why
        assert served.client.put("/api/payload", json={"mass_kg": 3.0}, headers=h).json()["payload_kg"] == 3.0
        assert served.client.post("/api/disable", headers=h).status_code == 200
        r = served.client.post("/api/enable", headers=h)
        assert r.status_code == 409, r.text
        m = re.search(r"configured (\S+) kg but the wrist sensor measures (\S+) kg", r.json()["detail"])
        assert m and float(m.group(1)) == 3.0 and float(m.group(2)) == pytest.approx(1.5, rel=0.1), r.text
        assert served.client.put("/api/payload", json={"mass_kg": est["mass_kg"]}, headers=h).status_code == 200
        assert served.client.post("/api/enable", headers=h).json()["enabled"]
        assert served.client.post("/api/ft/rebias", headers=h).status_code == 200  # SensorRebias crosses too
        r = served.client.post(f"/api/recordings/{rec_id}/stop", headers=h)
        assert r.status_code == 200, r.text
        path = tmp_path / "payload.mcap"
        path.write_bytes(served.client.get(f"/api/recordings/{rec_id}.mcap").content)
        states = [s for _, s in read_messages(path, "/state")]
        payloads = sorted({round(s["payload_kg"], 3) for s in states})
        assert payloads == sorted({0.0, round(est["mass_kg"], 3), 3.0}), payloads
        assert all(len(s["force_current_n"]) == 3 and isinstance(s["force_drift"], bool) for s in states)
        assert all(len(s["force_difference_n"]) == 3 for s in states)
    finally:
        served.kill()
