"""Roles and failed tokens through a real ``wpconsole serve --host 0.0.0.0 --insecure-http`` (issue 22 part B).

Off loopback, by default: reads need a token (the viewer's or the operator's), the viewer token reads and streams
and every write with it is 403 (REST and WebSocket commands), no token is 401, the operator token works as before;
50 wrong tokens from one address get at most 5 answers of 401 within the minute and 429 with ``Retry-After`` for the
rest, while the right token from another address still works; every failure is in ``/events`` with its address,
and no token value is in any file the run wrote or in what it printed beyond the banner.

The server binds 0.0.0.0 but every client connects to 127.0.0.1; "another address" is another loopback source
address (127.0.0.2, 127.0.0.3: Linux routes all of 127.0.0.0/8 to lo).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from serve_process import ServeProcess
from server_support import TOKEN
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.console.access import MISSING_READ, VIEWER_WRITE
from server.formats.recording import read_messages

WRONG = [f"wrong-token-{i:04d}-xyzzy" for i in range(50)]


class OffLoopback(ServeProcess):
    """``wpconsole serve --host 0.0.0.0 --insecure-http``; its clients on 127.0.0.1 (the banner names 0.0.0.0)."""

    def __init__(self, tmp: Path, *args: str) -> None:
        self.tmp = tmp
        try:
            super().__init__(tmp, "--host", "0.0.0.0", "--insecure-http", *args, lease_timeout_s=120.0)
        except AssertionError:  # ServeProcess looks for http://127.0.0.1 in the banner
            if not hasattr(self, "p"):
                raise
        out = "".join(self.output)
        m = re.search(r"REST \+ WebSocket: http://0\.0\.0\.0:(\d+)/api", out)
        assert m, out
        self.port = int(m.group(1))
        self.url = f"http://127.0.0.1:{self.port}"
        viewer = re.search(r"viewer token: +(\S+)", out)
        assert viewer, out
        self.viewer = viewer.group(1)
        self.client = httpx.Client(base_url=self.url, timeout=30.0)  # a loaded 2-core machine

    def from_address(self, source: str) -> httpx.Client:
        """A client whose connections come from the loopback address ``source``."""
        transport = httpx.HTTPTransport(local_address=source)
        return httpx.Client(base_url=self.url, timeout=30.0, transport=transport)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OffLoopback]:
    s = OffLoopback(tmp_path_factory.mktemp("roles"), "--watchdog-s", "5")
    try:
        yield s
    finally:
        s.kill()


def ws_url(s: OffLoopback, query: str = "rate_hz=20") -> str:
    return f"ws://127.0.0.1:{s.port}/api/ws?{query}"


def ws_reply(ws: Any, **msg: object) -> dict[str, Any]:
    ws.send(json.dumps(msg))
    while True:
        m = json.loads(ws.recv(timeout=10.0))
        if m.get("type") == "reply" and m.get("id") == msg.get("id"):
            return m  # type: ignore[no-any-return]


def test_off_loopback_reads_need_a_token_and_either_token_reads(served: OffLoopback) -> None:
    c = served.client
    assert c.get("/api/health").status_code == 200  # the liveness probe stays open
    config = c.get("/api/config", headers=bearer(served.viewer))
    assert config.status_code == 200 and config.json()["read_requires_token"] is True
    for path in ("/api/state", "/api/config", "/api/control", "/api/recordings", "/api/fixtures", "/api/teach"):
        r = c.get(path)
        assert r.status_code == 401 and r.json()["detail"] == MISSING_READ, (path, r.text)
        assert c.get(path, headers=bearer(served.viewer)).status_code == 200, path
        assert c.get(path, headers=bearer(TOKEN)).status_code == 200, path
    with connect(ws_url(served)) as ws, pytest.raises(ConnectionClosed) as info:
        ws.recv(timeout=10.0)
    assert info.value.rcvd is not None and info.value.rcvd.code == 1008 and "token" in info.value.rcvd.reason
    with connect(ws_url(served), additional_headers=bearer(served.viewer)) as ws:
        sample = json.loads(ws.recv(timeout=10.0))
        assert sample["seq"] == 1 and "q_rad" in sample


def write_routes(served: OffLoopback) -> list[tuple[str, str]]:
    """Every (method, path) of the API that changes something, from its own OpenAPI description."""
    spec = served.client.get("/openapi.json").json()
    routes = []
    for path, ops in spec["paths"].items():
        for method in ops:
            if method.upper() in ("POST", "PUT", "PATCH", "DELETE"):
                concrete = path.replace("{rec_id}", "rec0").replace("{path_id}", "0123abcd")
                routes.append((method.upper(), concrete))
    return routes


def test_the_viewer_token_reads_but_every_write_is_403(served: OffLoopback) -> None:
    c = served.client
    routes = write_routes(served)
    assert len(routes) >= 25, routes
    for method, path in routes:
        r = c.request(method, path, headers=bearer(served.viewer), json={})
        expected = 404 if path == "/api/sim/drive_fault" else 403  # only on can-sim, before any token (sim.py)
        assert r.status_code == expected, (method, path, r.text)
        if expected == 403:
            assert r.json()["detail"] == VIEWER_WRITE
    with connect(ws_url(served), additional_headers=bearer(served.viewer)) as ws:
        for i, cmd in enumerate(("acquire", "enable", "stop", "mode", "release", "renew", "wall")):
            reply = ws_reply(ws, id=i, cmd=cmd, token=served.viewer, body={})
            assert reply["status"] == 403 and reply["detail"] == VIEWER_WRITE, (cmd, reply)
    assert c.get("/api/control", headers=bearer(served.viewer)).json()["held"] is False  # nothing changed
    assert c.get("/api/state", headers=bearer(served.viewer)).json()["enabled"] is False


def test_no_token_is_401_and_the_operator_works_as_before(served: OffLoopback) -> None:
    c = served.client
    assert c.post("/api/control/acquire", json={"owner": "nobody"}).status_code == 401
    lease = served.acquire("op")
    r = c.post("/api/enable", headers=served.h(lease))
    assert r.status_code == 200 and r.json()["enabled"] is True, r.text
    assert c.post("/api/disable", headers=served.h(lease)).status_code == 200
    with connect(ws_url(served), additional_headers=bearer(TOKEN)) as ws:
        assert ws_reply(ws, id=1, cmd="enable", token=TOKEN, lease=lease)["status"] == 200
        assert ws_reply(ws, id=2, cmd="disable", token=TOKEN, lease=lease)["status"] == 200
    assert c.post("/api/control/release", headers=served.h(lease)).status_code == 200


def test_wrong_tokens_are_limited_per_address_and_audited(served: OffLoopback, tmp_path: Path) -> None:
    op = served.from_address("127.0.0.2")
    lease = op.post("/api/control/acquire", json={"owner": "rec", "force": True}, headers=bearer(TOKEN)).json()
    rec = op.post("/api/recordings", json={"name": "roles"}, headers=served.h(lease["lease"])).json()["id"]
    attacker = served.from_address("127.0.0.3")
    answers = []
    for i, wrong in enumerate(WRONG):  # reads and writes alike
        if i % 2:
            r = attacker.get("/api/state", headers=bearer(wrong))
        else:
            r = attacker.post("/api/control/acquire", json={"owner": "mallory", "force": True}, headers=bearer(wrong))
        answers.append(r)
    codes = [r.status_code for r in answers]
    print(f"50 wrong tokens from 127.0.0.3: {codes.count(401)} x 401, {codes.count(429)} x 429")
    assert codes[:5] == [401] * 5 and codes[5:] == [429] * 45, codes
    retry = [int(r.headers["Retry-After"]) for r in answers[5:]]
    assert all(1 <= s <= 60 for s in retry), retry
    assert "too many failed authentications" in answers[-1].json()["detail"]
    # The right token from the limited address learns nothing either; from another address it works.
    assert attacker.get("/api/state", headers=bearer(TOKEN)).status_code == 429
    with connect(ws_url(served), additional_headers=bearer(TOKEN)) as ws:  # 127.0.0.1: not limited
        taken = ws_reply(ws, id=1, cmd="acquire", token=TOKEN, body={"owner": "carol", "force": True})
        assert taken["status"] == 200, taken
    r = op.post("/api/control/acquire", json={"owner": "dave", "force": True}, headers=bearer(TOKEN))
    assert r.status_code == 200, r.text
    stopped = op.post(f"/api/recordings/{rec}/stop", headers=served.h(r.json()["lease"]))
    assert stopped.status_code == 200, stopped.text
    events = [m for _, m in read_messages(served.tmp / f"{rec}.mcap", "/events")]
    failed = [e for e in events if e["event"] == "auth_failed"]
    limited = [e for e in events if e["event"] == "auth_limited"]
    assert len(failed) == 5 and len(limited) == 46, (len(failed), len(limited))
    assert {e["address"] for e in failed + limited} == {"127.0.0.3"}
    assert {e["kind"] for e in failed} == {"POST /api/control/acquire", "GET /api/state"}
    # (the recording may also hold "rec"'s own acquire: the audit is queued, the recording's start is not)
    taken_by = {e["owner"]: e["address"] for e in events if e["event"] in ("lock_acquired", "lock_forced")}
    assert (taken_by["carol"], taken_by["dave"]) == ("127.0.0.1", "127.0.0.2"), taken_by
    refused = [e for e in events if e["event"] == "command" and e["kind"] == "POST /api/control/acquire"]
    assert len(refused) == 25 and all(e["address"] == "127.0.0.3" and e["outcome"] == "refused" for e in refused)


def test_no_token_value_in_any_file_or_printed_line_beyond_the_banner(served: OffLoopback) -> None:
    root = served.tmp
    secrets = [TOKEN, served.viewer, *WRONG]
    files = [p for p in root.rglob("*") if p.is_file()]
    assert any(p.suffix == ".mcap" for p in files), files
    for path in files:
        data = path.read_bytes()
        assert not [t for t in secrets if t.encode() in data], path
    lines = served.output
    banner = [i for i, line in enumerate(lines) if TOKEN in line or served.viewer in line]
    assert [lines[i].split(":")[0].strip() for i in banner] == ["viewer token", "operator token"], banner
    assert not [line for line in lines if any(w in line for w in WRONG)]
