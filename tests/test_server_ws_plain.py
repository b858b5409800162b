"""A plain WebSocket client (no acks, ``async for msg in ws``) gets the asked rate for as long as it reads;
a client that stops reading skips samples and slows nobody."""

from __future__ import annotations

import asyncio
import itertools
import json
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import websockets
from server_support import Served, serve
from websockets.sync.client import connect

RATE_HZ = 50.0
READ_S = 10.0


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    # The loop as served, under SCHED_FIFO (the tests' default is normal scheduling, tests/conftest.py): the claim
    # is about the loop's own rate, which without it follows the load of the machine's other processes.
    with serve(recordings_dir=tmp_path_factory.mktemp("rec"), realtime=True) as s:
        yield s


def rate(msgs: list[dict[str, Any]]) -> float:
    """Samples per second of the server's send clock (``stamp_s``), not of this client's (it may lag)."""
    return (len(msgs) - 1) / (msgs[-1]["stamp_s"] - msgs[0]["stamp_s"])


def tick_rate(msgs: list[dict[str, Any]]) -> float:
    """Loop ticks per second of the server's clock over ``msgs``."""
    return (msgs[-1]["tick"] - msgs[0]["tick"]) / (msgs[-1]["stamp_s"] - msgs[0]["stamp_s"])


async def read_plainly(url: str, seconds: float, out: list[dict[str, Any]]) -> None:
    """What a script does: connect and iterate, nothing else."""
    async with websockets.connect(url) as ws:
        end = time.monotonic() + seconds
        async for raw in ws:
            out.append(json.loads(raw))
            if time.monotonic() > end:
                break


def test_a_plain_client_gets_50_hz_for_10_s_and_a_stalled_one_slows_nobody(srv: Served) -> None:
    msgs: list[dict[str, Any]] = []
    url = f"ws://127.0.0.1:{srv.port}/api/ws?rate_hz={RATE_HZ:g}"
    reader = threading.Thread(target=lambda: asyncio.run(read_plainly(url, READ_S, msgs)), daemon=True)
    reader.start()
    deadline = time.monotonic() + 20.0
    while len(msgs) < 150 and time.monotonic() < deadline:  # ~3 s alone first: the baseline
        time.sleep(0.02)
    assert len(msgs) >= 150, f"the plain client got only {len(msgs)} samples"
    alone = len(msgs)
    # A client that stops reading: a tiny receive buffer, and the library stops reading once 1 message waits.
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", srv.port))
    stalled = connect(
        f"ws://127.0.0.1:{srv.port}/api/ws?rate_hz=100", sock=sock, compression=None, max_queue=1, ping_interval=None
    )
    stall_start = time.time()
    try:
        reader.join(READ_S + 10.0)
        assert not reader.is_alive()
        stall_s = time.time() - stall_start
        # Resume reading: what was in the buffers comes first, then fresh samples; the slots in between skipped.
        first = json.loads(stalled.recv(timeout=2.0))
        stale = 0
        while True:
            m = json.loads(stalled.recv(timeout=2.0))
            if time.time() - m["stamp_s"] < 0.2:
                break
            stale += 1
    finally:
        stalled.close()
    total, with_stall = rate(msgs), rate(msgs[alone:])
    print(
        f"plain client: {len(msgs)} samples, {total:.1f} Hz over {READ_S:g} s, {rate(msgs[:alone]):.1f} Hz alone, "
        f"{with_stall:.1f} Hz beside the stalled client; stalled client: {stale + 1} stale samples after "
        f"{stall_s:.1f} s (of {100 * stall_s:.0f} slots), fresh at seq {m['seq']}"
    )
    assert total == pytest.approx(RATE_HZ, rel=0.10)
    assert msgs[-1]["stamp_s"] - msgs[0]["stamp_s"] >= READ_S - 0.5  # the stream went on: not 8 and stop
    assert with_stall == pytest.approx(RATE_HZ, rel=0.10)
    assert all(b["seq"] == a["seq"] + 1 for a, b in itertools.pairwise(msgs))
    # The loop kept ticking beside the stalled client (ticks per server second, against before it came).
    assert tick_rate(msgs[alone:]) / tick_rate(msgs[:alone]) > 0.9
    # The stalled client skipped most of its slots (nothing queued in the server to burst out later), and on
    # resuming read what its socket buffers held (bounded: BoundedWebSocketProtocol), then fresh samples.
    slots = 100 * stall_s
    assert first["seq"] >= 1 and m["seq"] < 0.3 * slots
    assert stale < 200, f"{stale} stale samples: the socket buffers held {stale / 100:.1f} s of the stall"
