"""Releasing the control lock leaves the arm disabled (holding), through the hub and through REST; and the
auth matrix from a state that each refused request would change: refused, it changes nothing; accepted, it
does change that state (so the "nothing changed" check could fail)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from server_support import TOKEN, Served, serve

from controller import Controller
from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from hardware.description import simpartner_description
from hardware.sim import SimArm
from server.console.hub import Hub
from server.control.loop import ControlLoop
from server.errors import LockConflict

HUB_TOKEN = "release-test-token-123"


@pytest.fixture()
def hub() -> Iterator[Hub]:
    arm = SimArm(simpartner_description(), control_period_s=0.002)
    loop = ControlLoop(
        arm,
        Controller(ArmModel.from_description(arm.description)),
        rate_hz=500.0,
        backend="sim",
        watchdog_s=5.0,
        world=arm,
    )
    h = Hub(loop, ArmModel.from_description(arm.description), token=HUB_TOKEN, lease_timeout_s=60.0)
    loop.start()
    h.start()
    yield h
    h.stop()
    loop.stop()
    arm.close()


def test_releasing_the_lock_through_the_hub_disables_the_arm(hub: Hub) -> None:
    lease = hub.acquire(HUB_TOKEN, "holder")
    hub.apply(HUB_TOKEN, lease, ArmCommand("enable"))
    snap = hub.wait_tick(hub.latest().tick + 5, timeout_s=5.0)  # type: ignore[union-attr]
    assert snap is not None and snap.enabled
    hub.release(HUB_TOKEN, lease)
    assert not hub.control_status().held
    after = hub.wait_tick(snap.tick + 5, timeout_s=5.0)  # the disable is applied by the next tick
    assert after is not None and not after.enabled and not after.stopped and after.faults == ()
    q = np.array(after.arm.q_rad)
    held = hub.wait_tick(after.tick + 100, timeout_s=5.0)
    assert held is not None and not held.enabled
    np.testing.assert_array_equal(held.arm.q_rad, q)  # the brakes hold the pose
    with pytest.raises(LockConflict, match="not held"):
        hub.send(HUB_TOKEN, lease, ArmCommand("enable"))  # the released lease moves nothing


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=60.0, watchdog_s=5.0) as s:
        yield s


def settled_state(srv: Served, ticks: int = 5) -> dict[str, Any]:
    """/api/state once ``ticks`` more ticks ran (every command sent before has been applied by then)."""
    loop = srv.runtime.loop
    snap = loop.wait_tick(loop.latest().tick + ticks, timeout_s=5.0)  # type: ignore[union-attr]
    assert snap is not None
    return srv.state()


def test_releasing_the_lock_through_rest_disables_the_arm(srv: Served) -> None:
    owner = srv.acquire("rest-holder")
    assert srv.client.post("/api/reset", headers=srv.auth(owner)).status_code == 200
    assert srv.client.post("/api/enable", headers=srv.auth(owner)).json()["enabled"]
    r = srv.client.post("/api/control/release", headers=srv.auth(owner))
    assert r.status_code == 200, r.text
    s = settled_state(srv)
    assert not s["enabled"] and not s["stopped"] and s["faults"] == []
    assert s["control"] == {"held": False, "owner": None}
    assert srv.client.post("/api/enable", headers=srv.auth(owner)).status_code == 409


# Each case: (method, path, body, prepare(srv, lease) -> None, observe(srv) -> value). prepare puts the
# console in a state that the request changes; observe reads that state.
def _mode(srv: Served) -> object:
    return settled_state(srv)["mode"]


def _gains(srv: Served) -> object:
    return settled_state(srv)["gains"]["stiffness_n_per_m"]


def _enabled(srv: Served) -> object:
    return settled_state(srv)["enabled"]


def _stopped(srv: Served) -> object:
    return settled_state(srv)["stopped"]


def _world(field: str) -> Callable[[Served], object]:
    return lambda srv: getattr(srv.runtime.hub.world(), field)  # type: ignore[union-attr]


def _recordings(srv: Served) -> object:
    return sum(1 for r in srv.runtime.recordings.list() if r.running)


def _lease_age(srv: Served) -> object:
    return srv.runtime.hub.lock._last_active_s


def _holder(srv: Served) -> object:
    return srv.runtime.hub.control_status()


def _post(path: str) -> Callable[[Served, str], None]:
    def prepare(srv: Served, lease: str) -> None:
        assert srv.client.post(path, headers=srv.auth(lease)).status_code == 200

    return prepare


def _put(path: str, body: dict[str, Any]) -> Callable[[Served, str], None]:
    def prepare(srv: Served, lease: str) -> None:
        assert srv.client.put(path, json=body, headers=srv.auth(lease)).status_code == 200

    return prepare


def _nothing(srv: Served, lease: str) -> None:
    pass


def _enable(srv: Served, lease: str) -> None:
    _post("/api/reset")(srv, lease)
    _post("/api/enable")(srv, lease)


def _stop(srv: Served, lease: str) -> None:
    _post("/api/stop")(srv, lease)


CASES: list[tuple[str, str, dict[str, Any] | None, Callable[[Served, str], None], Callable[[Served], object]]] = [
    ("PUT", "/api/mode", {"mode": "hold"}, _put("/api/mode", {"mode": "follow"}), _mode),
    ("PUT", "/api/gains", {"stiffness_n_per_m": [1234.0] * 3}, _put("/api/mode", {"mode": "follow"}), _gains),
    ("POST", "/api/enable", None, _post("/api/reset"), _enabled),
    ("POST", "/api/disable", None, _enable, _enabled),
    ("POST", "/api/reset", None, _stop, _stopped),
    ("PUT", "/api/sim/payload", {"mass_kg": 0.5}, _put("/api/sim/payload", {"mass_kg": 0.0}), _world("payload")),
    ("PUT", "/api/sim/external_force", {"force_n": [3.0, 0.0, 0.0]}, _nothing, _world("force")),
    ("PUT", "/api/sim/wall", {"enabled": True}, _put("/api/sim/wall", {"enabled": False}), _world("wall")),
    ("POST", "/api/recordings", {"name": "matrix"}, _nothing, _recordings),
    ("POST", "/api/control/renew", None, _nothing, _lease_age),
    ("POST", "/api/control/release", None, _nothing, _holder),
]


@pytest.mark.parametrize(("method", "path", "body", "prepare", "observe"), CASES, ids=[c[1] for c in CASES])
def test_refused_requests_change_nothing_that_the_accepted_one_changes(  # type: ignore[no-untyped-def]
    srv: Served, method: str, path: str, body: dict[str, Any] | None, prepare, observe
) -> None:
    stale = srv.acquire("displaced")
    owner = srv.acquire("owner")  # forced: ``stale`` is now a real lease that lost the lock
    prepare(srv, owner)
    before = observe(srv)
    refused = [
        ({"X-Control-Lease": owner}, 401),  # no token
        ({"Authorization": "Bearer wrong-token-xyz", "X-Control-Lease": owner}, 401),
        ({"Authorization": TOKEN, "X-Control-Lease": owner}, 401),  # not Bearer
        (srv.auth(), 409),  # token, no lease
        (srv.auth(stale), 409),  # the displaced owner's lease
    ]
    for headers, code in refused:
        r = srv.client.request(method, path, json=body, headers=headers)
        assert r.status_code == code, (headers, r.text)
        if code == 409:
            assert "'owner'" in r.json()["detail"], r.text
    assert observe(srv) == before, "a refused request changed the state"
    r = srv.client.request(method, path, json=body, headers=srv.auth(owner))
    assert r.status_code == 200, r.text
    assert observe(srv) != before, "the accepted request must change what the refused ones left alone"
    if path == "/api/recordings":
        srv.client.post(f"/api/recordings/{r.json()['id']}/stop", headers=srv.auth(owner))


def test_a_refused_stop_changes_nothing(srv: Served) -> None:
    owner = srv.acquire("owner")
    _enable(srv, owner)
    assert _enabled(srv) is True
    for headers, code in (({}, 401), ({"Authorization": "Bearer nope"}, 401), ({"Authorization": TOKEN}, 401)):
        assert srv.client.post("/api/stop", headers=headers).status_code == code
    s = settled_state(srv)
    assert s["enabled"] and not s["stopped"]
    assert srv.client.post("/api/stop", headers=srv.auth()).status_code == 200  # token only
    s = settled_state(srv)
    assert s["stopped"] and not s["enabled"]
