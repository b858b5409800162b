"""Payload and wrist-sensor endpoints through REST on the simulated arm (real uvicorn, the real loop):
``POST /api/payload/identify``, ``PUT /api/payload``, the enable check, ``POST /api/ft/rebias``, and both
force estimates side by side in ``/api/state``."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import numpy as np
import pytest
from server_support import Served, serve
from websockets.sync.client import connect

from controller.commands import SensorRebias


@pytest.fixture()
def srv(tmp_path) -> Iterator[Served]:  # type: ignore[no-untyped-def]
    with serve(recordings_dir=tmp_path, lease_timeout_s=60.0) as s:
        yield s


def ticks(srv: Served, n: int) -> dict:  # type: ignore[type-arg]
    """Wait for ``n`` more ticks of the loop (events, not sleeps); the state after them."""
    loop = srv.runtime.loop
    snap = loop.latest()
    start = snap.tick if snap else 0
    while True:
        snap = loop.wait_tick(snap.tick if snap else 0, 2.0)
        assert snap is not None
        if snap.tick >= start + n:
            return srv.state()


def test_a_held_mass_is_identified_stored_and_checked_at_enable(srv: Served) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    r = srv.client.post("/api/payload/identify", headers=h)
    assert r.status_code == 409 and "enabled" in r.json()["detail"], r.text  # not enabled
    assert srv.client.put("/api/sim/payload", json={"mass_kg": 1.5}, headers=h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).status_code == 200  # no payload configured: no check
    held = ticks(
        srv, 500
    )  # the hold sags by m g / K = 0.5 mm and settles; identify averages the ticks it sees (polled)
    r = srv.client.post("/api/payload/identify", headers=h)
    assert r.status_code == 200, r.text
    est = r.json()
    print("identified", est)
    assert est["sensor_mass_kg"] == pytest.approx(1.5, rel=0.10)
    # 0.5 s of control time, averaged over the ticks identify saw: it polls the newest, so a starved request thread
    # sees fewer (33 of 500 in a run of the suite on a loaded 2-core machine), never one
    assert est["mass_kg"] == est["sensor_mass_kg"] and est["samples"] >= 10 and est["duration_s"] >= 0.5
    # the currents' estimate, within what their friction band can hide
    assert abs(est["current_mass_kg"] - 1.5) <= est["current_uncertainty_kg"] + 0.15 * 1.5
    state = ticks(srv, 100)
    assert state["payload_kg"] == est["mass_kg"]
    print("currents' force holding 1.5 kg: before", held["force_current_n"], "after", state["force_current_n"])
    assert held["force_current_n"][2] < -5.0  # the currents saw the weight as a push down
    assert np.linalg.norm(state["wrench_n"]) < 1.0  # the payload's weight is taken out of both estimates
    # what is left of the currents' force is the joints' static friction, which lands where the sag's path
    # leaves it (tick timing): within the band the identification reports. Without the payload taken out it
    # would be the weight less at most that band, more than the band at this pose (so this can fail)
    friction_band_n = est["current_uncertainty_kg"] * 9.81
    weight_n = 1.5 * 9.81
    assert weight_n - friction_band_n > friction_band_n
    residual_n = np.linalg.norm(state["force_current_n"])
    assert residual_n <= friction_band_n, (residual_n, friction_band_n)
    # a configured 3 kg with 1.5 kg held: enable refused by the loop, naming both masses
    assert srv.client.put("/api/payload", json={"mass_kg": 3.0}, headers=h).json()["payload_kg"] == 3.0
    assert srv.client.post("/api/disable", headers=h).status_code == 200
    ticks(srv, 50)
    r = srv.client.post("/api/enable", headers=h)
    assert r.status_code == 409, r.text
    detail = r.json()["detail"]
    print("refused:", detail)
    m = re.fullmatch(
        r"enable refused: payload configured (\S+) kg but the wrist sensor measures (\S+) kg .*0\.5 kg.*", detail
    )
    assert m is not None and float(m.group(1)) == 3.0 and float(m.group(2)) == pytest.approx(1.5, rel=0.1), detail
    assert not ticks(srv, 5)["enabled"]
    # a matching payload: enable accepted
    assert srv.client.put("/api/payload", json={"mass_kg": 1.5}, headers=h).status_code == 200
    ticks(srv, 50)
    r = srv.client.post("/api/enable", headers=h)
    assert r.status_code == 200 and r.json()["enabled"], r.text


@pytest.mark.parametrize("body", [{"mass_kg": -0.1}, {"mass_kg": 20.5}, {"mass_kg": "1"}, {}, {"mass_kg": 1, "x": 2}])
def test_bad_payloads_are_refused_and_change_nothing(srv: Served, body: dict) -> None:  # type: ignore[type-arg]
    lease = srv.acquire()
    r = srv.client.put("/api/payload", json=body, headers=srv.auth(lease))
    assert r.status_code == 422, r.text
    assert srv.state()["payload_kg"] == 0.0


def test_identify_refuses_a_moving_arm(srv: Served) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    assert srv.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    srv.client.put("/api/sim/external_force", json={"force_n": [20.0, 0.0, 0.0]}, headers=h)
    ticks(srv, 100)
    r = srv.client.post("/api/payload/identify", headers=h)
    assert r.status_code == 409 and "still" in r.json()["detail"], r.text
    assert srv.state()["payload_kg"] == 0.0


def _setpoint_after_rebias(srv: Served, h: dict[str, str], command: SensorRebias | None) -> tuple[float, float]:
    """(|set-point before - after| [m], F/K [m]) for a re-bias under a constant 30 N push at K = 5000 N/m."""
    before = np.array(ticks(srv, 1)["setpoint_m"])
    if command is None:
        r = srv.client.post("/api/ft/rebias", headers=h)
        assert r.status_code == 200, r.text
    else:
        srv.runtime.hub.dispatch(command, "test").result(2.0)
    after = np.array(ticks(srv, 600)["setpoint_m"])
    return float(np.linalg.norm(after - before)), 30.0 / 5000.0


def test_rebias_under_a_push_does_not_move_the_setpoint(srv: Served) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    k = {"stiffness_n_per_m": [5000.0] * 3}
    assert srv.client.put("/api/gains", json=k, headers=h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    rest = np.array(ticks(srv, 50)["setpoint_m"])
    srv.client.put("/api/sim/external_force", json={"force_n": [30.0, 0.0, 0.0]}, headers=h)
    pushed = np.array(ticks(srv, 1500)["setpoint_m"])
    assert pushed[0] - rest[0] == pytest.approx(30.0 / 5000.0, rel=0.15)  # the spring's offset F/K
    moved, f_over_k = _setpoint_after_rebias(srv, h, None)
    state = srv.state()
    print(f"re-anchored re-bias moved the set-point {moved * 1e3:.4f} mm (F/K = {f_over_k * 1e3:.1f} mm)")
    assert moved < 1e-4
    assert np.linalg.norm(state["wrench_n"]) < 1.0 and state["enabled"]  # the push is the new zero
    # the push released reads -30 N against the new zero (the set-point sits F/K back); a re-bias there
    # without the re-anchor: the set-point springs back by F/K
    srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, 0.0]}, headers=h)
    ticks(srv, 1500)
    jumped, _ = _setpoint_after_rebias(srv, h, SensorRebias(reanchor=False))
    print(f"without the re-anchor it jumped {jumped * 1e3:.3f} mm")
    assert jumped == pytest.approx(f_over_k, rel=0.2)


def test_both_estimates_side_by_side_in_state(srv: Served) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, -40.0]}, headers=h)
    state = ticks(srv, 800)
    sensor, current, diff = (np.array(state[k]) for k in ("wrench_n", "force_current_n", "force_difference_n"))
    print("sensor", sensor, "current", current, "difference", diff)
    assert sensor[2] == pytest.approx(-40.0, abs=3.0)
    np.testing.assert_allclose(diff, sensor - current, atol=1e-9)
    assert current[2] < -20.0  # the currents see the push too (beyond their friction band)
    assert state["force_drift"] is False
    with connect(srv.url.replace("http://", "ws://") + "/api/ws?rate_hz=50") as ws:  # the WebSocket carries them
        sample = json.loads(ws.recv(timeout=5.0))
    assert sample["force_current_n"][2] < -20.0 and len(sample["force_difference_n"]) == 3
    assert (sample["force_drift"], sample["payload_kg"]) == (False, 0.0)


def test_a_bad_tare_raises_the_drift_alarm_without_stopping(srv: Served) -> None:
    """Re-biasing under a push makes the sensor read zero while the currents still see the push: the two
    estimates disagree beyond ``cross_check_n`` (10 N) for ``cross_check_s`` (1 s): an alarm, not a stop."""
    lease = srv.acquire()
    h = srv.auth(lease)
    assert srv.client.post("/api/enable", headers=h).status_code == 200
    srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, -40.0]}, headers=h)
    assert ticks(srv, 800)["force_drift"] is False
    assert srv.client.post("/api/ft/rebias", headers=h).status_code == 200
    state = ticks(srv, 500)
    assert state["force_drift"] is False  # not yet: it must last cross_check_s
    state = ticks(srv, 1000)
    diff = np.linalg.norm(state["force_difference_n"])
    print(f"bad tare: sensor {state['wrench_n']}, currents {state['force_current_n']}, |difference| {diff:.1f} N")
    assert state["force_drift"] is True and diff > 20.0
    assert any(n.startswith("force estimates disagree") for n in state["notes"])
    assert state["enabled"] and state["faults"] == []
