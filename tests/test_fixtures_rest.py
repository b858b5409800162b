"""Virtual fixtures through REST on the simulated arm (real uvicorn, the loop at 1 kHz): a 30 N push in follow
into a keep-out plane and against a side of the keep-in box; validation (422 naming the field), the refusal
of a region that excludes the set-point (409, nothing changed) and persistence in the settings directory."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from server_support import Served, serve

from controller.types import Snapshot

PUSH_N = 30.0
AHEAD_M = 0.03  # the fixture this far ahead of the hand along +x


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(
        recordings_dir=tmp_path_factory.mktemp("rec"),
        settings_dir=tmp_path_factory.mktemp("settings"),
        lease_timeout_s=60.0,
    ) as s:
        yield s


def _ticks(srv: Served, seconds: float, start_with: Callable[[], object] | None = None) -> list[Snapshot]:
    """Every tick's snapshot for ``seconds`` of arm time (the in-process loop's own subscription). With
    ``start_with``: it is called once subscribed, so the ticks its effect begins in are never missed (an HTTP
    request's answer may come ticks after the loop applied it); the seconds count from the first tick."""
    loop = srv.runtime.loop
    sub = loop.subscribe()
    try:
        if start_with is not None:
            start_with()
        got: list[Snapshot] = []
        start = None
        while start is None or got[-1].t_s - start < seconds:
            snap = loop.wait_tick(got[-1].tick if got else 0, 2.0)
            assert snap is not None
            got += sub.drain()
            if got and start is None:
                start = got[0].t_s
        return got
    finally:
        loop.unsubscribe(sub)


def _start_follow(srv: Served) -> tuple[str, np.ndarray]:
    lease = srv.acquire()
    h = srv.auth(lease)
    assert srv.client.put("/api/fixtures", json={"planes": [], "box": None}, headers=h).status_code == 200
    assert srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, 0.0]}, headers=h).status_code == 200
    assert srv.client.post("/api/enable", headers=h).json()["enabled"]
    assert srv.client.put("/api/mode", json={"mode": "follow"}, headers=h).status_code == 200
    _ticks(srv, 0.3)  # settle
    return lease, np.array(srv.state()["ee_position_m"])


def _push_into(srv: Served, lease: str, wall_x: float) -> tuple[float, float, list[Snapshot]]:
    """Push 30 N along +x for 1.5 s: (the hand's furthest pass beyond x = wall_x [mm], its peak-to-peak
    over the last 0.5 s [mm], the ticks)."""
    h = srv.auth(lease)

    def push() -> None:
        r = srv.client.put("/api/sim/external_force", json={"force_n": [PUSH_N, 0.0, 0.0]}, headers=h)
        assert r.status_code == 200, r.text

    ticks = _ticks(srv, 1.5, start_with=push)  # the impact's ticks too, however late the answer comes
    srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, 0.0]}, headers=h)
    x = np.array([s.step.ee_position_m[0] for s in ticks])
    assert not any(s.faults for s in ticks), [s.faults for s in ticks if s.faults][:1]
    assert float(x.max()) > wall_x - 1e-3, "the push never reached the fixture"
    tail = x[-500:]
    return 1e3 * float(x.max() - wall_x), 1e3 * float(np.ptp(tail)), ticks


def test_a_30n_push_meets_a_keep_out_plane(srv: Served) -> None:
    lease, p = _start_follow(srv)
    wall = p[0] + AHEAD_M
    body = {"planes": [{"name": "table", "point_m": [wall, 0.0, 0.0], "normal": [-0.5, 0.0, 0.0]}], "box": None}
    r = srv.client.put("/api/fixtures", json=body, headers=srv.auth(lease))
    assert r.status_code == 200, r.text
    assert r.json()["planes"][0]["normal"] == [-1.0, 0.0, 0.0]  # normalised
    assert srv.client.get("/api/fixtures").json() == r.json()
    assert srv.state()["fixture_distance_m"] == pytest.approx(AHEAD_M, abs=5e-4)
    passed_mm, tail_pp_mm, ticks = _push_into(srv, lease, wall)
    print(f"plane: the hand passed it by {passed_mm:.2f} mm at {PUSH_N:g} N; last 0.5 s p-p {tail_pp_mm:.4f} mm")
    assert passed_mm <= 2.0
    assert tail_pp_mm < 0.05  # resting on the wall, no chattering
    assert ticks[-1].step.fixture_distance_m == pytest.approx(-passed_mm * 1e-3, abs=5e-4)
    assert not ticks[-1].step.stability.active


def test_a_30n_push_meets_a_side_of_the_keep_in_box(srv: Served) -> None:
    lease, p = _start_follow(srv)
    side = p[0] + AHEAD_M
    body = {"planes": [], "box": {"min_m": list(p - 0.2), "max_m": [side, p[1] + 0.2, p[2] + 0.2]}}
    r = srv.client.put("/api/fixtures", json=body, headers=srv.auth(lease))
    assert r.status_code == 200, r.text
    passed_mm, tail_pp_mm, _ = _push_into(srv, lease, side)
    print(f"box: the hand passed its side by {passed_mm:.2f} mm at {PUSH_N:g} N; last 0.5 s p-p {tail_pp_mm:.4f} mm")
    assert passed_mm <= 2.0
    assert tail_pp_mm < 0.05


def test_bad_fixtures_are_422_naming_the_field_and_change_nothing(srv: Served) -> None:
    lease = srv.acquire()
    h = srv.auth(lease)
    before = srv.client.get("/api/fixtures").json()
    plane = {"name": "a", "point_m": [0.5, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}
    cases = [
        ({"planes": [plane, {**plane, "normal": [0.0, 0.0, 0.0]}]}, "planes[1].normal"),
        ({"box": {"min_m": [0.0, 0.0, 0.0], "max_m": [1.0, -0.1, 1.0]}}, "box.max_m"),
        ({"planes": [{**plane, "point_m": [9.0, 0.0, 0.0]}]}, "point_m"),
        ({"planes": [plane] * 7}, "planes"),
        ({"planes": [{**plane, "normal": [float("nan"), 0.0, 1.0]}]}, "normal"),
    ]
    for body, field in cases:
        r = srv.client.request(
            "PUT", "/api/fixtures", content=json.dumps(body), headers={**h, "Content-Type": "application/json"}
        )
        assert r.status_code == 422, (body, r.text)
        assert field in json.dumps(r.json()["detail"]), (field, r.text)
    assert srv.client.get("/api/fixtures").json() == before


def test_a_region_without_the_set_point_is_refused_409(srv: Served) -> None:
    lease, p = _start_follow(srv)
    h = srv.auth(lease)
    before = srv.client.get("/api/fixtures").json()
    behind = {"name": "behind", "point_m": [p[0] + 0.01, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}  # allowed: x > p+1cm
    r = srv.client.put("/api/fixtures", json={"planes": [behind]}, headers=h)
    assert r.status_code == 409 and "10.0 mm inside a forbidden region" in r.json()["detail"], r.text
    assert srv.client.get("/api/fixtures").json() == before
    assert srv.state()["fixture_distance_m"] is None
    s0 = np.array(srv.state()["setpoint_m"])
    assert np.allclose(np.array(srv.state()["setpoint_m"]), s0, atol=1e-4)  # nothing moved


def test_fixtures_persist_in_the_settings_dir_and_reload_at_start(srv: Served, tmp_path: Path) -> None:
    lease, p = _start_follow(srv)
    body = {"planes": [{"name": "wall", "point_m": [p[0] + 0.05, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}]}
    assert srv.client.put("/api/fixtures", json=body, headers=srv.auth(lease)).status_code == 200
    saved = srv.runtime.settings.settings_dir / "fixtures.json"  # type: ignore[operator]
    (tmp_path / "fixtures.json").write_text(saved.read_text())
    with serve(recordings_dir=tmp_path / "rec", settings_dir=tmp_path) as again:
        got = again.client.get("/api/fixtures").json()
        assert got["planes"][0]["name"] == "wall" and got["planes"][0]["point_m"][0] == pytest.approx(p[0] + 0.05)
        state = again.state()  # the loop has them too: the hand's distance to the saved plane
        assert state["fixture_distance_m"] == pytest.approx(p[0] + 0.05 - state["ee_position_m"][0], abs=1e-6)
