"""Drive faults rehearsed through a served console (issue 24, point 9): on ``wpconsole serve --backend can-sim``,
``PUT /api/sim/drive_fault`` reaches the emulated drive inside the control process through the command path; each
kind latches the fault it causes, naming the node, the arm stops, enable is refused, reset recovers, and nothing
re-enables by itself. Token and lease as the other simulated-world routes (404 on ``sim``: test_faults_load)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from serve_process import ServeProcess, fault_codes
from server_support import wait_for

#: Each kind, the node it is injected into, the fault code the driver latches and what its message names.
CASES = [("emcy", 3, "emcy", "node 3 (elbow)"), ("reboot", 2, "reboot", "node 2"), ("heartbeat_loss", 4,
         "heartbeat_lost", "node 4")]  # fmt: skip


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    served = ServeProcess(tmp_path_factory.mktemp("rec"), "--backend", "can-sim", "--watchdog-s", "5")
    try:
        yield served
    finally:
        served.kill()


@pytest.fixture(scope="module")
def lease(srv: ServeProcess) -> str:
    return srv.acquire()


def _state(srv: ServeProcess) -> dict:  # type: ignore[type-arg]
    return srv.client.get("/api/state").json()  # type: ignore[no-any-return]


@pytest.mark.parametrize(("kind", "node", "code", "names"), CASES, ids=[c[0] for c in CASES])
def test_an_injected_drive_fault_latches_stops_and_reset_recovers(
    srv: ServeProcess, lease: str, kind: str, node: int, code: str, names: str
) -> None:
    c, h = srv.client, srv.h(lease)
    assert c.post("/api/reset", headers=h).status_code == 200
    assert wait_for(lambda: fault_codes(_state(srv)) == [], 30.0), _state(srv)["faults"]
    r = c.post("/api/enable", headers=h)
    assert r.status_code == 200 and r.json()["enabled"], r.text
    r = c.put("/api/sim/drive_fault", json={"node": node, "kind": kind}, headers=h)
    assert r.status_code == 200, r.text
    state = wait_for(lambda: code in fault_codes(s := _state(srv)) and s, 10.0)
    assert state, _state(srv)["faults"]
    fault = next(f for f in state["faults"] if f["code"] == code)
    assert names in fault["message"], fault
    assert state["stopped"] and not state["enabled"]
    r = c.post("/api/enable", headers=h)
    assert r.status_code == 409, r.text  # refused while it is latched
    # reset recovers once the cause is gone (a lost heartbeat comes back after HEARTBEAT_LOSS_S; a rebooted drive is
    # configured again): asked again until the faults clear
    assert wait_for(lambda: c.post("/api/reset", headers=h).status_code == 200 and fault_codes(_state(srv)) == [],
                    30.0, 0.2), _state(srv)["faults"]  # fmt: skip
    t0 = _state(srv)["t_s"]
    later = wait_for(lambda: (s := _state(srv))["t_s"] > t0 + 0.5 and s, 30.0)
    assert later and not later["enabled"] and not later["stopped"], later  # nothing re-enables by itself
    r = c.post("/api/enable", headers=h)
    assert r.status_code == 200 and r.json()["enabled"], r.text
    assert c.post("/api/disable", headers=h).status_code == 200


def test_drive_fault_refusals(srv: ServeProcess, lease: str) -> None:
    c = srv.client
    body = {"node": 1, "kind": "emcy"}
    assert c.put("/api/sim/drive_fault", json=body).status_code == 401  # no token
    assert c.put("/api/sim/drive_fault", json=body, headers=srv.h()).status_code == 409  # no lease
    r = c.put("/api/sim/drive_fault", json={"node": 9, "kind": "emcy"}, headers=srv.h(lease))
    assert r.status_code == 422 and "node" in r.text and "1-5" in r.text, r.text
    r = c.put("/api/sim/drive_fault", json={"node": 1, "kind": "fire"}, headers=srv.h(lease))
    assert r.status_code == 422 and "kind" in r.text, r.text
    assert fault_codes(_state(srv)) == []  # nothing was injected
