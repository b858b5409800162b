"""The rules behind roles, failed tokens and HTTP hygiene (issue 22 part B), in-process and on loopback.

Which routes are writes has one source (the ``Operator`` dependency; ``server.console.access.WRITE_METHODS``
says the same), the limiter's sliding minute on a fake clock, the off-loopback defaults of the settings, loopback
keeping today's behaviour, the headers on every answer and CORS only for the origins named.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute
from server_support import TOKEN, serve

from server.console.access import OPEN_PATHS, VIEWER_WRITE, WRITE_METHODS
from server.console.app import create_app
from server.console.headers import PAGE_CSP
from server.console.ratelimit import FailureLimit, TooManyFailures
from server.console.routes import deps
from server.inprocess import build_runtime
from server.settings import OFF_LOOPBACK_FAILURES_PER_MIN, Settings, load_settings

VIEWER = "test-viewer-token-9876543210"


def calls(dependant: Any) -> set[Callable[..., Any]]:
    """Every dependency function under ``dependant`` (the route's own, its router's, theirs)."""
    out: set[Callable[..., Any]] = set()
    for d in dependant.dependencies:
        out.add(d.call)
        out |= calls(d)
    return out


def test_every_write_route_checks_the_operator_and_every_read_route_the_reader(tmp_path: Any) -> None:
    settings = Settings(token=TOKEN, viser=False, recordings_dir=tmp_path)  # type: ignore[arg-type]
    app = create_app(build_runtime(settings))
    writes, reads = [], []
    routers = [getattr(r, "original_router", None) for r in app.routes]  # FastAPI keeps each included router
    routes = [route for router in routers if router is not None for route in router.routes]
    for route in routes:
        if isinstance(route, APIWebSocketRoute):
            continue
        if not isinstance(route, APIRoute):
            continue  # FastAPI's /docs and /openapi.json: the API's description, no arm data
        deps_of = calls(route.dependant)
        methods = route.methods or set()
        if methods & WRITE_METHODS:
            assert deps.operator in deps_of, route.path
            writes.append(route.path)
        else:
            assert methods <= {"GET", "HEAD"}, route.path
            assert deps.operator not in deps_of, route.path
            assert (deps.reader in deps_of) != (route.path in OPEN_PATHS), route.path
            reads.append(route.path)
    print(f"{len(writes)} write routes, {len(reads)} read routes")
    assert len(writes) >= 25 and len(reads) >= 10


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_the_limit_counts_a_sliding_minute_per_address() -> None:
    clock = Clock()
    limit = FailureLimit(5, clock=clock)
    for _ in range(5):
        limit.check("10.0.0.9")
        limit.failed("10.0.0.9")
        clock.t += 1.0
    with pytest.raises(TooManyFailures) as info:
        limit.check("10.0.0.9")
    assert info.value.status == 429 and info.value.retry_after_s == 55  # the first failure (t = 1000) is 5 s old
    assert info.value.headers == {"Retry-After": "55"}
    limit.check("10.0.0.8")  # another address is not affected
    clock.t = 1000.0 + 60.0  # the first failure leaves the window: one more try
    limit.check("10.0.0.9")
    limit.failed("10.0.0.9")
    with pytest.raises(TooManyFailures) as info:
        limit.check("10.0.0.9")
    assert info.value.retry_after_s == 1  # the second failure (t = 1001) leaves at 1061
    assert limit.failures("10.0.0.9") == 5
    clock.t += 3600.0
    limit.check("10.0.0.9")
    assert limit.failures("10.0.0.9") == 0


def test_the_limit_remembers_a_bounded_number_of_addresses() -> None:
    limit = FailureLimit(2, clock=Clock(), max_addresses=3)
    for a in ("a", "b", "c", "d"):
        limit.failed(a)
        limit.failed(a)
    assert [limit.failures(a) for a in ("a", "b", "c", "d")] == [0, 2, 2, 2]  # the oldest one forgotten


def test_off_loopback_defaults_and_loopback_keeps_todays() -> None:
    off = load_settings(host="0.0.0.0")
    assert off.read_requires_token is True and off.auth_failures_per_min == OFF_LOOPBACK_FAILURES_PER_MIN == 5
    on = load_settings(host="127.0.0.1")
    assert on.read_requires_token is False and on.auth_failures_per_min is None
    chosen = load_settings(host="192.168.1.10", read_requires_token=False, auth_failures_per_min=20)
    assert chosen.read_requires_token is False and chosen.auth_failures_per_min == 20
    assert Settings.model_validate_json(off.model_dump_json()).read_requires_token is True  # the child reads it back


def test_on_loopback_reads_stay_open_and_wrong_tokens_are_not_limited() -> None:
    with serve(viewer_token=VIEWER) as s:
        assert s.client.get("/api/state").status_code == 200
        assert s.client.get("/api/state", headers={"Authorization": "Bearer not-looked-at"}).status_code == 200
        wrong = [
            s.client.post("/api/enable", headers={"Authorization": f"Bearer wrong-{i:03d}-token"}) for i in range(8)
        ]
        assert [r.status_code for r in wrong] == [401] * 8
        r = s.client.post("/api/control/acquire", json={"owner": "v"}, headers={"Authorization": f"Bearer {VIEWER}"})
        assert r.status_code == 403 and r.json()["detail"] == VIEWER_WRITE
        assert s.client.get("/api/control").json()["held"] is False


def test_a_limit_on_loopback_when_asked_and_its_429_names_when_to_retry() -> None:
    with serve(auth_failures_per_min=2, read_requires_token=True, viewer_token=VIEWER) as s:
        codes = [
            s.client.get("/api/state", headers={"Authorization": f"Bearer bad-{i}-token"}).status_code for i in range(4)
        ]
        assert codes == [401, 401, 429, 429]
        r = s.client.get("/api/state", headers={"Authorization": f"Bearer {VIEWER}"})
        assert r.status_code == 429 and 1 <= int(r.headers["Retry-After"]) <= 60
        assert s.client.get("/api/state").status_code == 401  # no token: not an attempt, and still needed


def test_every_answer_has_nosniff_and_html_a_content_security_policy() -> None:
    with serve() as s:
        for r in (s.client.get("/api/state"), s.client.get("/api/nowhere"), s.client.post("/api/enable")):
            assert r.headers["x-content-type-options"] == "nosniff", r.url
            assert r.headers["referrer-policy"] == "no-referrer"
            assert "content-security-policy" not in r.headers  # JSON: nothing to run
        docs = s.client.get("/docs")
        assert docs.headers["content-type"].startswith("text/html")
        assert docs.headers["content-security-policy"] == PAGE_CSP and docs.headers["x-frame-options"] == "DENY"
        big = s.client.put("/api/gains", content=b"x" * (2 * 1024 * 1024), headers={"Content-Type": "application/json"})
        assert big.status_code == 413 and big.headers["x-content-type-options"] == "nosniff"  # the cap: issue 24's


PREFLIGHT = {"Access-Control-Request-Method": "PUT", "Access-Control-Request-Headers": "authorization"}


def test_no_cors_unless_an_origin_is_named() -> None:
    with serve() as s:
        r = s.client.options("/api/mode", headers={"Origin": "http://lab.example", **PREFLIGHT})
        assert "access-control-allow-origin" not in r.headers and r.status_code == 405
        r = s.client.get("/api/state", headers={"Origin": "http://lab.example"})
        assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    with serve(cors_origins=("http://lab.example",)) as s:
        r = s.client.options("/api/mode", headers={"Origin": "http://lab.example", **PREFLIGHT})
        assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "http://lab.example"
        assert "authorization" in r.headers["access-control-allow-headers"].lower()
        r = s.client.options("/api/mode", headers={"Origin": "http://elsewhere.example", **PREFLIGHT})
        assert r.status_code == 400 and "access-control-allow-origin" not in r.headers
        r = s.client.get("/api/state", headers={"Origin": "http://lab.example"})
        assert r.headers["access-control-allow-origin"] == "http://lab.example"
