"""The auth and lock matrix: every state-changing endpoint x (no token, wrong token, other owner, owner).

STOP is the one deliberate exception: it needs the token but not the lease (tested below).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from server_support import TOKEN, Served, serve, wait_for

MATRIX_PATH = "0000abcd"  # a taught path saved before the calls that need one

# (method, path, body) of every state-changing call that needs token + lease
ENDPOINTS: list[tuple[str, str, dict | None]] = [  # type: ignore[type-arg]
    ("PUT", "/api/mode", {"mode": "hold"}),
    ("PUT", "/api/gains", {"stiffness_n_per_m": [1000.0, 1000.0, 1000.0]}),
    ("POST", "/api/enable", None),
    ("POST", "/api/disable", None),
    ("POST", "/api/reset", None),
    ("PUT", "/api/sim/payload", {"mass_kg": 0.5}),
    ("PUT", "/api/sim/external_force", {"force_n": [0.0, 0.0, 0.0]}),
    ("PUT", "/api/sim/wall", {"enabled": False}),
    ("POST", "/api/recordings", {"name": "matrix"}),
    ("POST", "/api/ft/rebias", None),
    ("POST", "/api/payload/identify", None),  # the owner's call enables the arm first (it needs it enabled)
    ("PUT", "/api/payload", {"mass_kg": 0.0}),
    ("POST", "/api/teach/start", {"name": "matrix"}),
    ("POST", "/api/teach/stop", None),  # a path is being taught first (started by the owner below if not)
    ("DELETE", f"/api/teach/{MATRIX_PATH}", None),
    ("POST", f"/api/teach/{MATRIX_PATH}/replay", {"speed": 1.0}),  # the arm is enabled first
    ("POST", "/api/replay/stop", None),
    ("PUT", "/api/fixtures", {"planes": [], "box": None}),
    ("PUT", "/api/stability", {"enabled": True}),
    ("PUT", "/api/collision", {"enabled": True, "reaction": "stop", "sensitivity": 1.0}),
    ("POST", "/api/control/renew", None),
    ("POST", "/api/control/release", None),
]


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=60.0) as s:
        yield s


def call(srv: Served, method: str, path: str, body: dict | None, headers: dict[str, str]):  # type: ignore[no-untyped-def,type-arg]
    return srv.client.request(method, path, json=body, headers=headers)


@pytest.mark.parametrize(("method", "path", "body"), ENDPOINTS, ids=[p for _, p, _ in ENDPOINTS])
def test_matrix(srv: Served, method: str, path: str, body: dict | None) -> None:  # type: ignore[type-arg]
    owner = srv.acquire("owner", force=True)
    if path == "/api/payload/identify" or path.endswith("/replay"):
        assert srv.client.post("/api/enable", headers=srv.auth(owner)).status_code == 200
    if MATRIX_PATH in path:
        _save_path_at_the_hand(srv)
    if path == "/api/teach/stop" and srv.runtime.teach.teaching is None:
        assert srv.client.post("/api/teach/start", json={"name": "m"}, headers=srv.auth(owner)).status_code == 200
    if path == "/api/teach/stop":
        t0 = srv.state()["t_s"]
        assert wait_for(lambda: srv.state()["t_s"] > t0 + 0.1, 10.0)  # samples to save
    state_before = srv.state()
    r = call(srv, method, path, body, {"X-Control-Lease": owner})
    assert r.status_code == 401, r.text
    r = call(srv, method, path, body, {"Authorization": "Bearer wrong-token-xyz", "X-Control-Lease": owner})
    assert r.status_code == 401, r.text
    r = call(srv, method, path, body, {"Authorization": TOKEN, "X-Control-Lease": owner})  # not Bearer
    assert r.status_code == 401, r.text
    r = call(srv, method, path, body, srv.auth())  # token, no lease
    assert r.status_code == 409 and "owner" in r.json()["detail"], r.text
    r = call(srv, method, path, body, srv.auth("someone-elses-lease"))  # another owner's (stale) lease
    assert r.status_code == 409 and "owner" in r.json()["detail"], r.text
    after = srv.state()
    assert (after["mode"], after["gains"], after["stopped"], after["enabled"], after["payload_kg"]) == (
        state_before["mode"],
        state_before["gains"],
        state_before["stopped"],
        state_before["enabled"],
        state_before["payload_kg"],
    )  # refused requests changed nothing
    r = call(srv, method, path, body, srv.auth(owner))
    assert r.status_code == 200, r.text
    if path == "/api/recordings":
        srv.client.post(f"/api/recordings/{r.json()['id']}/stop", headers=srv.auth(owner))
    if path.endswith("/replay"):
        assert r.json()["mode"] == "replay"
        assert srv.client.post("/api/replay/stop", headers=srv.auth(owner)).json()["replay"] is None
        assert srv.client.post("/api/disable", headers=srv.auth(owner)).status_code == 200
    if path == "/api/payload/identify":
        assert srv.state()["payload_kg"] == r.json()["mass_kg"]  # stored
        assert srv.client.post("/api/disable", headers=srv.auth(owner)).status_code == 200


def _save_path_at_the_hand(srv: Served) -> None:
    p = srv.state()["ee_position_m"]
    end = [p[0], p[1], p[2] + 0.01]
    srv.runtime.teach.store.save(MATRIX_PATH, "matrix", [0.0, 1.0], [p, end])


def test_stop_needs_the_token_but_not_the_lease(srv: Served) -> None:
    """A person next to the arm must be able to stop it without taking control first."""
    owner = srv.acquire("owner", force=True)
    assert srv.client.post("/api/enable", headers=srv.auth(owner)).status_code == 200
    assert srv.client.post("/api/stop").status_code == 401
    assert srv.client.post("/api/stop", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert not srv.state()["stopped"]
    r = srv.client.post("/api/stop", headers=srv.auth("not-the-lease"))
    assert r.status_code == 200, r.text
    after = srv.state()
    assert after["stopped"] and not after["enabled"]
    assert srv.client.post("/api/reset", headers=srv.auth()).status_code == 409, "reset still needs the lease"
    assert srv.client.post("/api/reset", headers=srv.auth(owner)).status_code == 200
    assert not srv.state()["stopped"] and not srv.state()["enabled"]


def test_displaced_owner_is_refused_naming_the_new_holder(srv: Served) -> None:
    first = srv.acquire("first", force=True)
    srv.acquire("second", force=True)
    r = srv.client.post("/api/enable", headers=srv.auth(first))
    assert r.status_code == 409 and "second" in r.json()["detail"]


def test_acquire_needs_only_the_token(srv: Served) -> None:
    assert srv.client.post("/api/control/acquire", json={"owner": "x", "force": True}).status_code == 401
    r = srv.client.post(
        "/api/control/acquire", json={"owner": "x", "force": True}, headers={"Authorization": "Bearer no"}
    )
    assert r.status_code == 401
    r = srv.client.post("/api/control/acquire", json={"owner": "x", "force": True}, headers=srv.auth())
    assert r.status_code == 200 and len(r.json()["lease"]) >= 16


def test_recording_stop_needs_token_and_lease(srv: Served) -> None:
    owner = srv.acquire("owner", force=True)
    rec_id = srv.client.post("/api/recordings", json={"name": "auth"}, headers=srv.auth(owner)).json()["id"]
    path = f"/api/recordings/{rec_id}/stop"
    assert srv.client.post(path).status_code == 401
    assert srv.client.post(path, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert srv.client.post(path, headers=srv.auth()).status_code == 409
    assert srv.client.post(path, headers=srv.auth(owner)).status_code == 200
