"""The state stream: typed states from the console's WebSocket ``/api/ws?rate_hz=N`` (plain: no acks).

The console sends the newest tick at the asked rate (1-100 Hz) for as long as the client reads; a slow
reader skips samples, nobody waits for it. When the connection drops (a console killed or hung: the
supervisor's standby takes over on the same port in < 1 s) the stream connects again for up to
``reconnect_s`` and counts what it missed as a ``Gap``: the loop's ticks between the last sample before and
the first after (the control process keeps ticking across a console restart). ``gaps`` lists them,
``reconnects`` counts the connections after the first. No sample for ``stall_s`` counts as a dropped
connection (a hung console keeps its socket open). ``ConsoleUnreachable`` when no console answers in time;
a refused socket (wrong token, a bad rate) raises ``Unauthorized`` / ``Invalid`` at once.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlencode

from websockets.asyncio.client import ClientConnection as AsyncConnection
from websockets.asyncio.client import connect as async_connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.sync.client import ClientConnection
from websockets.sync.client import connect as sync_connect

from wpconsole_client.decode import decode
from wpconsole_client.errors import ConsoleError, ConsoleUnreachable, Invalid, Unauthorized
from wpconsole_client.types import State

#: The WebSocket's close code for a refused socket (a token, or a bad query value).
POLICY_VIOLATION = 1008
#: How long the stream tries to reconnect before ``ConsoleUnreachable`` [s].
RECONNECT_S = 10.0
#: The pause between two connection attempts [s].
RETRY_S = 0.05


@dataclass(frozen=True)
class Gap:
    """Samples missed across a reconnection: the last tick before and the first after, the loop's ticks and
    time between (None when the loop itself restarted: its ticks began again), and the wall time without data."""

    after_tick: int
    resumed_tick: int
    lost_ticks: int | None
    lost_s: float | None
    wall_s: float


class _Core:
    """What both streams share: the URL, decoding, and the gap accounting."""

    def __init__(self, url: str, rate_hz: float, headers: dict[str, str], check: Callable[[], None]) -> None:
        scheme, rest = url.split("://", 1)
        query = urlencode({"rate_hz": f"{rate_hz:g}"})
        self.ws_url = f"{'wss' if scheme == 'https' else 'ws'}://{rest.rstrip('/')}/api/ws?{query}"
        self.headers = headers
        self.check = check
        self.stall_s = max(3.0, 10.0 / rate_hz)
        self.gaps: list[Gap] = []
        self.reconnects = 0
        self.seq: int | None = None
        self.stamp_s: float | None = None
        self._connections = 0
        self._last: State | None = None
        self._dropped_at: float | None = None

    def sample(self, text: str | bytes) -> State:
        data: dict[str, Any] = json.loads(text)
        self.seq, self.stamp_s = data.get("seq"), data.get("stamp_s")
        state = decode(State, data)
        if self._dropped_at is not None and self._last is not None:
            before, wall = self._last, time.monotonic() - self._dropped_at
            restarted = state.tick <= before.tick
            lost_s = None if restarted or state.t_s is None or before.t_s is None else state.t_s - before.t_s
            lost = None if restarted else state.tick - before.tick - 1
            self.gaps.append(Gap(before.tick, state.tick, lost, lost_s, wall))
        self._dropped_at = None
        self._last = state
        return state

    def connected(self) -> None:
        self._connections += 1
        self.reconnects = self._connections - 1

    def dropped(self) -> None:
        if self._dropped_at is None:
            self._dropped_at = time.monotonic()

    def refused(self, exc: ConnectionClosed) -> ConsoleError | None:
        """The error for a socket the console closed on purpose (1008), None for a lost connection."""
        rcvd = exc.rcvd
        if rcvd is None or rcvd.code != POLICY_VIOLATION:
            return None
        reason = rcvd.reason
        if "token" in reason:
            return Unauthorized(reason, method="WS", path="/api/ws")
        return Invalid(reason, field=reason.split(" ", 1)[0], method="WS", path="/api/ws")


class Stream:
    """Iterate typed states (a context manager too: leaving it closes the socket)."""

    def __init__(self, core: _Core, reconnect_s: float = RECONNECT_S) -> None:
        self._core, self._reconnect_s = core, reconnect_s
        self._ws: ClientConnection | None = None

    gaps = property(lambda self: self._core.gaps, doc="the gaps seen so far")
    reconnects = property(lambda self: self._core.reconnects, doc="connections after the first")
    seq = property(lambda self: self._core.seq, doc="the last sample's number on its connection")

    def __iter__(self) -> Iterator[State]:
        return self

    def __next__(self) -> State:
        core = self._core
        while True:
            core.check()
            ws = self._ws or self._connect()
            try:
                text = ws.recv(timeout=core.stall_s)
            except ConnectionClosed as exc:
                if (err := core.refused(exc)) is not None:
                    raise err from None
                self._lost()
                continue
            except (TimeoutError, OSError):
                self._lost()
                continue
            return core.sample(text)

    def _lost(self) -> None:
        self._core.dropped()
        self.close()

    def _connect(self) -> ClientConnection:
        deadline = time.monotonic() + self._reconnect_s
        while True:
            self._core.check()
            try:
                ws = sync_connect(self._core.ws_url, additional_headers=self._core.headers, open_timeout=2.0)
            except (OSError, InvalidHandshake, TimeoutError, ConnectionClosed) as exc:  # closed mid-handshake: retry
                if time.monotonic() > deadline:
                    raise ConsoleUnreachable(self._core.ws_url, f"{type(exc).__name__}: {exc}") from None
                time.sleep(RETRY_S)
                continue
            self._ws = ws
            self._core.connected()
            return ws

    def close(self) -> None:
        ws, self._ws = self._ws, None
        if ws is not None:
            ws.close()

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncStream:
    """``async for state in console.stream(...)`` (an async context manager too)."""

    def __init__(self, core: _Core, reconnect_s: float = RECONNECT_S) -> None:
        self._core, self._reconnect_s = core, reconnect_s
        self._ws: AsyncConnection | None = None

    gaps = property(lambda self: self._core.gaps, doc="the gaps seen so far")
    reconnects = property(lambda self: self._core.reconnects, doc="connections after the first")
    seq = property(lambda self: self._core.seq, doc="the last sample's number on its connection")

    def __aiter__(self) -> AsyncIterator[State]:
        return self

    async def __anext__(self) -> State:
        core = self._core
        while True:
            core.check()
            ws = self._ws or await self._connect()
            try:
                text = await asyncio.wait_for(ws.recv(), core.stall_s)
            except ConnectionClosed as exc:
                if (err := core.refused(exc)) is not None:
                    raise err from None
                await self._lost()
                continue
            except (TimeoutError, OSError):
                await self._lost()
                continue
            return core.sample(text)

    async def _lost(self) -> None:
        self._core.dropped()
        await self.aclose()

    async def _connect(self) -> AsyncConnection:
        deadline = time.monotonic() + self._reconnect_s
        while True:
            self._core.check()
            try:
                ws = await async_connect(self._core.ws_url, additional_headers=self._core.headers, open_timeout=2.0)
            except (OSError, InvalidHandshake, TimeoutError, ConnectionClosed) as exc:  # closed mid-handshake: retry
                if time.monotonic() > deadline:
                    raise ConsoleUnreachable(self._core.ws_url, f"{type(exc).__name__}: {exc}") from None
                await asyncio.sleep(RETRY_S)
                continue
            self._ws = ws
            self._core.connected()
            return ws

    async def aclose(self) -> None:
        ws, self._ws = self._ws, None
        if ws is not None:
            await ws.close()

    async def __aenter__(self) -> AsyncStream:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()
