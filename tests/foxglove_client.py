"""Test support: a Foxglove WebSocket client written from the protocol (subprotocol ``foxglove.sdk.v1``).

The server sends ``serverInfo`` and ``advertise`` as JSON text; the client sends ``subscribe`` with its own
subscription ids; data arrives as binary frames: opcode 1, subscription id (uint32 LE), log time (uint64 LE
ns), then the message (JSON here).
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 1


@dataclass
class Received:
    """What one session saw: the advertised channels by topic, and (log time ns, message) per topic."""

    server_info: dict[str, Any]
    channels: dict[str, dict[str, Any]]
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)


async def _session(url: str, topics: tuple[str, ...], duration_s: float) -> Received:
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:  # type: ignore[list-item]
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo", info
        channels: dict[str, dict[str, Any]] = {}
        deadline = time.monotonic() + 10.0
        while not all(t in channels for t in topics):
            msg = json.loads(await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic())))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        subs = {i + 1: t for i, t in enumerate(topics)}
        wanted = [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
        out = Received(info, channels, {t: [] for t in topics})
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                break
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                sub_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                out.messages[subs[sub_id]].append((log_time_ns, json.loads(frame[13:])))
        return out


def receive(url: str, topics: tuple[str, ...], duration_s: float) -> Received:
    """Connect to ``url``, wait for ``topics`` to be advertised, subscribe, collect for ``duration_s``."""
    return asyncio.run(_session(url, topics, duration_s))


def rate_from_t_s(samples: list[tuple[int, Any]]) -> float:
    """Samples per second of the loop's own time (``t_s`` of each /state sample): CI load cannot fake it."""
    t = [m["t_s"] for _, m in samples]
    assert len(t) >= 2, len(t)
    return (len(t) - 1) / (t[-1] - t[0])
