"""Whole-arm contact detection through REST, the state, the Python client and a recording (issue 23), on the simulated
arm: ``PUT /api/collision`` behind the token and the lease (401/403/409, 422 naming the field), ``collision`` in
``GET /api/state`` with nq-long lists, and a push on link3 that latches the fault ``collision`` naming the link: in
the state, in the recording's ``/state``, ``/faults`` and ``/events``, until a reset clears it."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from server_support import TOKEN, Served, serve, wait_for
from wpconsole_client import Console

from controller.collision_values import SENSITIVITY_BOUNDS
from server.formats.recording import read_messages

VIEWER = "collision-viewer-token-0123"
FIELDS = {
    "enabled", "armed", "reaction", "sensitivity", "margin", "residual_nm", "threshold_nm", "hand_n",
    "hand_threshold_n", "link", "retracting",
}  # fmt: skip
#: A push on link3 that the detector tells from a hand force (at sensitivity 2: thresholds half the default's).
LINK_PUSH = {"force_n": [0.0, 0.0, -40.0], "link": "link3", "point_m": [0.1, 0.0, 0.0]}


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=60.0, viewer_token=VIEWER) as s:
        yield s


def _put(srv: Served, body: object, headers: dict[str, str]):  # type: ignore[no-untyped-def]
    """PUT /api/collision with ``body`` as JSON text (NaN as the literal ``NaN``, which Python's JSON reads)."""
    return srv.client.put(
        "/api/collision", content=json.dumps(body), headers={**headers, "content-type": "application/json"}
    )


def test_the_state_has_the_detector_with_one_value_per_joint(srv: Served) -> None:
    st = srv.state()
    c = st["collision"]
    assert c is not None and set(c) == FIELDS
    nq = len(st["q_rad"])
    assert len(c["residual_nm"]) == len(c["threshold_nm"]) == nq == 5
    assert c["enabled"] is True and c["reaction"] in ("stop", "retract") and c["link"] is None


def test_put_collision_needs_the_token_and_the_lease(srv: Served) -> None:
    lease = srv.acquire()
    body = {"enabled": True, "reaction": "retract", "sensitivity": 2.5}
    assert _put(srv, body, {"X-Control-Lease": lease}).status_code == 401
    assert _put(srv, body, {"Authorization": "Bearer wrong-token-xyz", "X-Control-Lease": lease}).status_code == 401
    assert _put(srv, body, {"Authorization": f"Bearer {VIEWER}", "X-Control-Lease": lease}).status_code == 403
    r = _put(srv, body, srv.auth())  # the token, no lease
    assert r.status_code == 409 and "tester" in r.json()["detail"], r.text  # naming the holder
    assert srv.state()["collision"]["reaction"] == "stop"  # nothing applied
    r = _put(srv, body, srv.auth(lease))
    assert r.status_code == 200, r.text
    c = r.json()["collision"]
    assert (c["enabled"], c["reaction"], c["sensitivity"]) == (True, "retract", 2.5)
    c = _put(srv, {"enabled": False}, srv.auth(lease)).json()["collision"]  # the others keep their values
    assert (c["enabled"], c["reaction"], c["sensitivity"]) == (False, "retract", 2.5)
    assert _put(srv, {"enabled": True, "reaction": "stop", "sensitivity": 1}, srv.auth(lease)).status_code == 200


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"sensitivity": math.nan}, "sensitivity"),
        ({"sensitivity": math.inf}, "sensitivity"),
        ({"sensitivity": SENSITIVITY_BOUNDS[0] - 0.01}, "sensitivity"),
        ({"sensitivity": SENSITIVITY_BOUNDS[1] + 0.01}, "sensitivity"),
        ({"sensitivity": "2"}, "sensitivity"),
        ({"reaction": "bounce"}, "reaction"),
        ({"enabled": "yes"}, "enabled"),
        ({"enabled": True, "margin": 3.0}, "margin"),
    ],
)
def test_a_bad_value_is_a_422_naming_the_field(srv: Served, body: dict[str, object], field: str) -> None:
    before = srv.state()["collision"]
    r = _put(srv, body, srv.auth(srv.acquire()))
    assert r.status_code == 422, r.text
    assert any(d["loc"][-1] == field for d in r.json()["detail"]), r.text
    after = srv.state()["collision"]
    assert (after["enabled"], after["reaction"], after["sensitivity"]) == (
        before["enabled"], before["reaction"], before["sensitivity"],
    )  # fmt: skip


def test_the_python_client_sets_it(srv: Served) -> None:
    c = Console(srv.url, TOKEN)
    with c.control(owner="collision-script", force=True) as arm:
        st = arm.set_collision(reaction="retract", sensitivity=0.5)
        assert st.collision is not None and (st.collision.reaction, st.collision.sensitivity) == ("retract", 0.5)
        assert len(st.collision.residual_nm) == len(st.q_rad)
        st = arm.set_collision(True, "stop", 1.0)
        assert st.collision is not None and (st.collision.enabled, st.collision.reaction) == (True, "stop")


def test_a_push_on_a_link_latches_the_fault_naming_it_in_the_state_and_the_recording(
    srv: Served, tmp_path: Path
) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    assert _put(srv, {"enabled": True, "reaction": "stop", "sensitivity": 2.0}, h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).json()["enabled"]
    wait_for(lambda: srv.state()["collision"]["armed"], 30.0)  # drives settled: the detector watches
    rec = srv.client.post("/api/recordings", json={"name": "collision"}, headers=h).json()["id"]
    srv.after_sim_s(0.2)
    assert srv.client.put("/api/sim/external_force", json=LINK_PUSH, headers=h).status_code == 200
    st = wait_for(lambda: (s := srv.state())["faults"] and s, 30.0)
    assert srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, 0.0]}, headers=h).status_code == 200
    fault = next(f for f in st["faults"] if f["code"] == "collision")
    assert "link3" in fault["message"] and "N m" in fault["message"], fault
    assert st["collision"]["link"] == "link3" and not st["enabled"]
    srv.after_sim_s(0.1)
    assert srv.client.post(f"/api/recordings/{rec}/stop", headers=h).status_code == 200
    cleared = srv.client.post("/api/reset", headers=h).json()
    assert cleared["collision"]["link"] is None and not cleared["faults"]
    path = tmp_path / "collision.mcap"
    path.write_bytes(srv.client.get(f"/api/recordings/{rec}.mcap").content)
    states = [m["collision"] for _, m in read_messages(path, "/state")]
    assert all(len(c["residual_nm"]) == len(c["threshold_nm"]) == 5 for c in states)
    armed = [c for c in states if c["armed"]]
    assert armed and all(t is not None and t > 0 for c in armed for t in c["threshold_nm"])
    assert [c["link"] for c in states][-1] == "link3" and states[0]["link"] is None
    faults = [f for _, m in read_messages(path, "/faults") for f in m["faults"]]
    assert any(f["code"] == "collision" and "link3" in f["message"] for f in faults)
    events = [m for _, m in read_messages(path, "/events") if m.get("event") == "collision"]
    assert len(events) == 1 and events[0]["link"] == "link3" and len(events[0]["residual_nm"]) == 5
