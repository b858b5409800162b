"""WebSocket /api/ws: delivered rate, a stalled client (credit window, ?ack=1) gets fresh data on resuming,
others unaffected; commands; bad parameters."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from server_support import TOKEN, Served, serve
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from server.console.ws import TOKEN_IN_URL


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), lease_timeout_s=60.0) as s:
        yield s


def ws_url(srv: Served, query: str) -> str:
    return f"ws://127.0.0.1:{srv.port}/api/ws?{query}"


def read_sample(ws: ClientConnection, timeout: float = 2.0) -> dict:  # type: ignore[type-arg]
    """The next telemetry sample (acknowledged), skipping command replies."""
    while True:
        msg = json.loads(ws.recv(timeout=timeout))
        if msg.get("type") == "reply":
            continue
        ws.send(json.dumps({"ack": msg["seq"]}))
        msg["age_s"] = time.time() - msg["stamp_s"]
        return msg  # type: ignore[no-any-return]


def count_for(ws: ClientConnection, seconds: float) -> int:
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        read_sample(ws)
        n += 1
    return n


def test_sample_has_the_state_fields_and_rate_is_within_10_percent(srv: Served) -> None:
    with connect(ws_url(srv, "rate_hz=50")) as ws:
        first = read_sample(ws)
        for key in ("t_s", "mode", "q_rad", "wrench_n", "ee_position_m", "gains", "loop", "control", "seq"):
            assert key in first
        t0 = time.monotonic()
        n = count_for(ws, 2.0)
        rate = n / (time.monotonic() - t0)
    assert rate == pytest.approx(50.0, rel=0.10)


def test_stalled_client_gets_fresh_data_on_resume_and_others_keep_their_rate(srv: Served) -> None:
    other_counts: list[int] = []

    def other() -> None:
        with connect(ws_url(srv, "rate_hz=50")) as ws2:
            read_sample(ws2)
            other_counts.append(count_for(ws2, 5.0))

    with connect(ws_url(srv, "rate_hz=100&ack=1")) as ws:  # the credit window, on request
        read_sample(ws)
        t = threading.Thread(target=other)
        t.start()
        time.sleep(5.0)  # this client stops reading (and acking) for 5 s
        resumed = time.monotonic()
        stale = 0
        while True:
            msg = read_sample(ws)
            if msg["age_s"] < 0.2:
                break
            stale += 1
        fresh_after_s = time.monotonic() - resumed
        t.join()
    assert stale <= 8  # at most the credit window was in flight
    assert fresh_after_s < 0.2, f"fresh data only {fresh_after_s:.3f} s after resuming"
    assert other_counts and other_counts[0] / 5.0 == pytest.approx(50.0, rel=0.10)


def test_commands_over_the_socket(srv: Served) -> None:
    with connect(ws_url(srv, "rate_hz=5")) as ws:

        def cmd(**msg: object) -> dict:  # type: ignore[type-arg]
            ws.send(json.dumps(msg))
            while True:
                m = json.loads(ws.recv(timeout=5.0))
                if m.get("type") == "reply" and m.get("id") == msg.get("id"):
                    return m  # type: ignore[no-any-return]

        assert cmd(id=1, cmd="acquire", token="wrong-token", body={"owner": "ws"})["status"] == 401
        r = cmd(id=2, cmd="acquire", token=TOKEN, body={"owner": "ws", "force": True})
        assert r["status"] == 200
        lease = r["lease"]
        assert cmd(id=3, cmd="enable", token=TOKEN)["status"] == 409  # no lease
        assert cmd(id=4, cmd="mode", token=TOKEN, lease=lease, body={"mode": "fly"})["status"] == 422
        assert cmd(id=5, cmd="mode", token=TOKEN, lease=lease, body={"mode": "follow"})["status"] == 200
        assert cmd(id=6, cmd="payload", token=TOKEN, lease=lease, body={"mass_kg": 0.5})["status"] == 200
        assert cmd(id=61, cmd="stop", token=TOKEN)["status"] == 200  # STOP: the token, not the lease
        r = cmd(id=62, cmd="enable", token=TOKEN, lease=lease)  # the loop's refusal, as REST reports it
        assert (r["status"], r["detail"]) == (409, "enable refused: the arm is stopped; reset first")
        assert cmd(id=63, cmd="reset", token=TOKEN, lease=lease)["status"] == 200
        assert cmd(id=7, cmd="release", token=TOKEN, lease=lease)["status"] == 200
    assert srv.state()["mode"] == "follow"


def closed_with(url: str, token: str | None = None) -> tuple[int, str]:
    headers = None if token is None else {"Authorization": f"Bearer {token}"}
    with connect(url, additional_headers=headers) as ws, pytest.raises(ConnectionClosed) as info:
        ws.recv(timeout=2.0)
    rcvd = info.value.rcvd
    assert rcvd is not None
    return rcvd.code, rcvd.reason


def test_bad_rate_and_missing_token_close_with_1008(tmp_path: Path) -> None:
    with serve(recordings_dir=tmp_path, read_requires_token=True) as s:
        code, reason = closed_with(ws_url(s, "rate_hz=50"))
        assert code == 1008 and "token" in reason
        code, reason = closed_with(ws_url(s, "rate_hz=50"), "wrong-token-1")
        assert code == 1008 and "wrong" in reason
        code, reason = closed_with(ws_url(s, "rate_hz=500"), TOKEN)
        assert code == 1008 and "rate_hz" in reason
        code, reason = closed_with(ws_url(s, "rate_hz=50&ack=1&window=0"), TOKEN)
        assert code == 1008 and "window" in reason
        code, reason = closed_with(ws_url(s, f"rate_hz=50&token={TOKEN}"), TOKEN)  # never in a URL, even with it
        assert code == 1008 and reason == TOKEN_IN_URL
        with connect(ws_url(s, "rate_hz=50"), additional_headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
            assert "q_rad" in read_sample(ws)
