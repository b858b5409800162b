"""A busy console never stops the arm for nothing (issue 24, points 7 and 8), against ``wpconsole serve`` with the
real 0.5 s console heartbeat: bodies over ``max_body_bytes`` are 413 before auth and parsing (from
``Content-Length`` and while streaming), viewers beyond ``max_viewers`` get 503, malformed WebSocket frames get a
reply naming what is wrong on a socket that stays open, and with a CPU hog on both cores 200 viewers at 100 Hz, a
30 MB body and the first fixtures PUT leave the arm enabled and ``loop_lag_ms`` under 200. All traffic to
127.0.0.1; the hog is two ``python -c 'while 1: pass'`` killed in a finally."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator

import pytest
from serve_process import ServeProcess, fault_codes
from server_support import TOKEN
from websockets.asyncio.client import connect as aconnect
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

#: The caps' defaults (settings ``max_body_bytes``, ``max_viewers``).
MAX_BODY_BYTES = 1024 * 1024
MAX_VIEWERS = 50
VIEWERS, VIEWER_RATE_HZ, LOAD_S = 200, 100, 5.0


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    served = ServeProcess(tmp_path_factory.mktemp("rec"), "--watchdog-s", "5", console_timeout_s=None)
    try:
        yield served
    finally:
        served.kill()


def _raw_post(srv: ServeProcess, path: str, content_length: int) -> str:
    """The status line the console answers a POST announcing ``content_length`` bytes with (no token), read before
    any of the body is sent; then the body is offered (the console closed the connection without reading it)."""
    host, port = srv.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=30) as s:
        s.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Length: {content_length}\r\n\r\n".encode())
        status = s.makefile("rb").readline().decode()
        try:
            for _ in range(content_length // 65536):
                s.sendall(b"x" * 65536)
        except OSError:  # closed: the body was never read
            pass
        return status


def _hog() -> list[subprocess.Popen[bytes]]:
    return [subprocess.Popen(["nice", "-n", "0", sys.executable, "-c", "while 1: pass"]) for _ in range(2)]


async def _viewers(url: str, n: int, seconds: float) -> tuple[list[int], list[int]]:
    """``n`` viewers at once for ``seconds``: the samples each accepted one read, the HTTP status of each refused."""
    got: list[int] = []
    refused: list[int] = []

    async def one() -> None:
        try:
            async with aconnect(url, open_timeout=60, close_timeout=5) as ws:
                count = 0
                aio = asyncio.get_running_loop()
                end = aio.time() + seconds
                while (left := end - aio.time()) > 0:
                    try:
                        await asyncio.wait_for(ws.recv(), timeout=left)
                    except TimeoutError:
                        break
                    count += 1
                got.append(count)
        except InvalidStatus as exc:
            refused.append(exc.response.status_code)

    await asyncio.gather(*(one() for _ in range(n)))
    return got, refused


def test_a_hog_on_both_cores_200_viewers_a_30_mb_body_and_fixtures_do_not_stop_the_arm(srv: ServeProcess) -> None:
    c = srv.client
    lease = srv.acquire()
    h = srv.h(lease)
    assert c.post("/api/reset", headers=h).status_code == 200
    assert c.post("/api/enable", headers=h).json()["enabled"]
    quiet_ms = srv.health()["loop_lag_ms"]  # type: ignore[index]
    hog = _hog()
    try:
        result: dict[str, tuple[list[int], list[int]]] = {}
        url = f"ws://127.0.0.1:{srv.url.rsplit(':', 1)[1]}/api/ws?rate_hz={VIEWER_RATE_HZ}"
        viewers = threading.Thread(target=lambda: result.update(v=asyncio.run(_viewers(url, VIEWERS, LOAD_S))))
        viewers.start()
        status = _raw_post(srv, "/api/enable", 30 * 1024 * 1024)
        x = c.get("/api/state").json()["ee_position_m"][0]
        plane = {"name": "far", "point_m": [x + 0.3, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}
        r = c.put("/api/fixtures", json={"planes": [plane], "box": None}, headers=h)  # the first since the start
        viewers.join(120)
        loaded_ms = srv.health()["loop_lag_ms"]  # type: ignore[index]  # the worst of the last 10 s: the whole load
        state = c.get("/api/state").json()
    finally:
        for p in hog:
            p.kill()
            p.wait()
    got, refused = result["v"]
    print(f"loop_lag_ms quiet {quiet_ms:.1f}, under the hog and the load {loaded_ms:.1f}; viewers: {len(got)} served"
          f" (samples each: min {min(got)}, max {max(got)} in {LOAD_S:g} s), {len(refused)} refused")  # fmt: skip
    assert status.startswith("HTTP/1.1 413"), status
    assert r.status_code == 200, r.text
    assert len(got) == MAX_VIEWERS and refused == [503] * (VIEWERS - MAX_VIEWERS)
    assert min(got) > 0
    assert state["enabled"] and not state["stopped"] and fault_codes(state) == [], state["faults"]
    assert loaded_ms < 200.0


def test_bodies_over_the_cap_are_413_before_auth_and_parsing(srv: ServeProcess) -> None:
    c = srv.client
    status = _raw_post(srv, "/api/enable", MAX_BODY_BYTES + 1)  # answered from the length alone
    assert status.startswith("HTTP/1.1 413"), status

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while it streams in
        for _ in range(2 * MAX_BODY_BYTES // 65536):
            yield b"{" * 65536

    r = c.post("/api/enable", content=chunks())
    assert r.status_code == 413 and "max_body_bytes" in r.json()["detail"], r.text
    r = c.post("/api/enable", content=b"{" * (MAX_BODY_BYTES - 1024))  # under the cap: on to the token check
    assert r.status_code == 401, r.text
    assert c.get("/api/health").json()["loop_lag_ms"] >= 0.0


def test_malformed_websocket_frames_are_answered_and_the_socket_stays_open(srv: ServeProcess) -> None:
    lease = srv.acquire("ws")
    port = srv.url.rsplit(":", 1)[1]
    with connect(f"ws://127.0.0.1:{port}/api/ws?rate_hz=5") as ws:
        frames: list[tuple[str | bytes, str]] = [
            (json.dumps({"id": 1, "cmd": "mode", "token": 5, "body": {"mode": "hold"}}), "token must be a string"),
            (b"\x01\x02", "binary frames are not taken"),
            ("{}", "a message needs cmd"),
            ("[1, 2]", "a message must be a JSON object"),
            (json.dumps({"id": 2, "cmd": "mode", "token": TOKEN, "body": [1]}), "body must be an object"),
            (json.dumps({"id": 3, "cmd": 7}), "cmd must be a string"),
        ]
        for frame, named in frames:
            ws.send(frame)
            reply = _reply(ws)
            assert reply["status"] == 422 and named in reply["detail"], (frame, reply)
        ws.send(json.dumps({"id": 4, "cmd": "renew", "token": TOKEN, "lease": lease}))
        reply = _reply(ws)
        assert (reply["id"], reply["status"]) == (4, 200), reply
        assert "tick" in json.loads(ws.recv(timeout=5))  # still streaming


def _reply(ws: object) -> dict:  # type: ignore[type-arg]
    while True:
        msg = json.loads(ws.recv(timeout=10))  # type: ignore[attr-defined]
        if msg.get("type") == "reply":
            return msg  # type: ignore[no-any-return]


def test_drive_faults_are_404_on_the_simulated_arm(srv: ServeProcess) -> None:
    r = srv.client.put("/api/sim/drive_fault", json={"node": 1, "kind": "emcy"})  # before the token: 404
    assert r.status_code == 404 and "'sim'" in r.json()["detail"], r.text
