"""``AsyncConsole``: the methods of ``Console`` as coroutines, for scripts that run an asyncio loop.

    async with AsyncConsole(url, token) as console:
        async with console.control(owner="watch") as arm:
            await arm.enable()
            async for state in arm.stream(rate_hz=50):
                ...

The lease is kept alive from a thread as in ``Console`` (a busy event loop cannot starve it).
"""

from __future__ import annotations

import time
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import httpx

from wpconsole_client import api
from wpconsole_client.api import Call
from wpconsole_client.base import REQUEST_TIMEOUT_S, ConsoleBase
from wpconsole_client.endpoints import async_method
from wpconsole_client.errors import ConsoleError, LeaseLost, WaitTimeout
from wpconsole_client.files import part_path, target_path
from wpconsole_client.stream import RECONNECT_S, AsyncStream
from wpconsole_client.types import RecordingInfo, State
from wpconsole_client.waiting import SETTLE_TOL_M, SETTLE_WINDOW_S, Predicate, Settled, describe

T = TypeVar("T")


class AsyncConsole(ConsoleBase):
    """A console at ``url`` with the operator ``token``; ``timeout_s`` per request. An async context manager."""

    def __init__(self, url: str | None = None, token: str | None = None, timeout_s: float = REQUEST_TIMEOUT_S) -> None:
        super().__init__(url, token)
        self._http = httpx.AsyncClient(base_url=self.url, timeout=timeout_s)

    state = async_method(api.state)
    config = async_method(api.config)
    health = async_method(api.health)
    control_status = async_method(api.control_status)
    mode = async_method(api.mode)
    gains = async_method(api.gains)
    enable = async_method(api.enable)
    disable = async_method(api.disable)
    stop = async_method(api.stop)
    reset = async_method(api.reset)
    payload = async_method(api.payload)
    identify_payload = async_method(api.identify_payload)
    rebias = async_method(api.rebias)
    fixtures = async_method(api.fixtures)
    set_fixtures = async_method(api.set_fixtures)
    stability = async_method(api.stability)
    set_collision = async_method(api.set_collision)
    teach_start = async_method(api.teach_start)
    teach_stop = async_method(api.teach_stop)
    taught_paths = async_method(api.taught_paths)
    taught_path = async_method(api.taught_path)
    delete_path = async_method(api.delete_path)
    replay = async_method(api.replay)
    stop_replay = async_method(api.stop_replay)
    start_recording = async_method(api.start_recording)
    stop_recording = async_method(api.stop_recording)
    recordings = async_method(api.recordings)
    sim_payload = async_method(api.sim_payload)
    sim_force = async_method(api.sim_force)
    sim_wall = async_method(api.sim_wall)

    async def _run(self, call: Call[T]) -> T:
        self._check(call)
        try:
            r = await self._http.request(call.method, call.path, json=call.body, headers=self._headers())
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        return self._answer(call, r.status_code, self._body(call, r.status_code, r.json))

    def control(self, owner: str = "script", force: bool = False) -> AsyncControl:
        """``async with console.control(owner=...) as arm:`` (see ``Console.control``)."""
        return AsyncControl(self, owner, force)

    def stream(self, rate_hz: float = 50.0, reconnect_s: float = RECONNECT_S) -> AsyncStream:
        """``async for state in console.stream(50)`` (see ``Console.stream``)."""
        return AsyncStream(self._stream_core(rate_hz), reconnect_s)

    async def wait_until(self, predicate: Predicate, timeout_s: float = 10.0, rate_hz: float = 50.0) -> State:
        """The first streamed state for which ``predicate(state)`` is true; ``WaitTimeout`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        last: State | None = None
        async with self.stream(rate_hz) as states:
            async for state in states:
                if predicate(state):
                    return state
                last = state
                if time.monotonic() > deadline:
                    break
        raise WaitTimeout(f"{describe(predicate)} did not hold within {timeout_s:g} s", last)

    async def settle(
        self, tol_m: float = SETTLE_TOL_M, window_s: float = SETTLE_WINDOW_S, timeout_s: float = 60.0
    ) -> State:
        """Wait until the hand moved less than ``tol_m`` on every axis over ``window_s`` of loop time."""
        return await self.wait_until(Settled(tol_m, window_s), timeout_s)

    def record(self, name: str | None = None) -> AsyncRecording:
        """``async with arm.record("sweep") as rec: ...``; then ``await rec.download(dir)``."""
        return AsyncRecording(self, name)

    async def download(self, recording_id: str, directory: str | Path = ".") -> Path:
        """Fetch a recording's MCAP file into ``directory``; its path."""
        self._check()
        target = target_path(directory, recording_id)
        tmp = part_path(target)
        call: Call[None] = Call("GET", api.mcap_path(recording_id), lambda _: None)
        try:
            async with self._http.stream("GET", call.path, headers=self._headers()) as r:
                if r.status_code >= 400:
                    await r.aread()
                    self._answer(call, r.status_code, self._body(call, r.status_code, r.json))
                with open(tmp, "wb") as f:
                    async for chunk in r.aiter_bytes():
                        f.write(chunk)
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        tmp.replace(target)
        return target

    async def close(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncConsole:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class AsyncControl:
    """The ``control()`` block of an ``AsyncConsole`` (``keeper`` once entered)."""

    def __init__(self, console: AsyncConsole, owner: str, force: bool) -> None:
        self.console, self.owner, self.force = console, owner, force

    @property
    def keeper(self) -> Any:
        return self.console.keeper

    async def __aenter__(self) -> AsyncConsole:
        c = self.console
        c._in_control()
        timeout_s = (await c.config()).lease_timeout_s
        c._begin_control(await c._run(api.acquire(self.owner, self.force)), timeout_s)
        return c

    async def __aexit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        c = self.console
        try:
            lost = c._end_control()
            if lost:
                if kind is None:
                    raise LeaseLost("the control lock was lost before the end of the control() block")
                return
            try:
                await c._run(api.release())
            except ConsoleError:
                if kind is None:
                    raise
        finally:
            c._forget_lease()


class AsyncRecording:
    """A recording started by ``record()`` on an ``AsyncConsole``."""

    def __init__(self, console: AsyncConsole, name: str | None) -> None:
        self.console, self.name = console, name
        self.info: RecordingInfo | None = None

    @property
    def id(self) -> str:
        if self.info is None:
            raise RuntimeError("the recording has not started: use it as `async with console.record(name) as rec:`")
        return self.info.id

    async def stop(self) -> RecordingInfo:
        if self.info is not None and self.info.running:
            self.info = await self.console.stop_recording(self.info.id)
        assert self.info is not None
        return self.info

    async def download(self, directory: str | Path = ".") -> Path:
        return await self.console.download(self.id, directory)

    async def __aenter__(self) -> AsyncRecording:
        self.info = await self.console.start_recording(self.name)
        return self

    async def __aexit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            await self.stop()
        except ConsoleError:
            if kind is None:
                raise
