"""``Console``: the console's REST API and state stream for a script (blocking calls).

    from wpconsole_client import Console

    console = Console("http://127.0.0.1:8000", token="...")
    print(console.state().ee_position_m)
    with console.control(owner="sweep") as arm:      # the lock, kept alive from a thread
        arm.reset(); arm.enable(); arm.mode("hold")
        arm.gains(stiffness_n_per_m=1000)
        settled = arm.settle()
    # leaving the block releases the lock: the console disables the arm

Every method of ``api.py`` is a method here (``endpoints.METHODS``); ``AsyncConsole`` has the same ones.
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
from wpconsole_client.endpoints import sync_method
from wpconsole_client.errors import ConsoleError, LeaseLost, WaitTimeout
from wpconsole_client.files import part_path, target_path
from wpconsole_client.stream import RECONNECT_S, Stream
from wpconsole_client.types import RecordingInfo, State
from wpconsole_client.waiting import SETTLE_TOL_M, SETTLE_WINDOW_S, Predicate, Settled, describe

T = TypeVar("T")


class Console(ConsoleBase):
    """A console at ``url`` with the operator ``token``; ``timeout_s`` per request. A context manager (closes)."""

    def __init__(self, url: str | None = None, token: str | None = None, timeout_s: float = REQUEST_TIMEOUT_S) -> None:
        super().__init__(url, token)
        self._http = httpx.Client(base_url=self.url, timeout=timeout_s)

    # --- the REST calls (signatures and docs from api.py) -------------------------------------------
    state = sync_method(api.state)
    config = sync_method(api.config)
    health = sync_method(api.health)
    control_status = sync_method(api.control_status)
    mode = sync_method(api.mode)
    gains = sync_method(api.gains)
    enable = sync_method(api.enable)
    disable = sync_method(api.disable)
    stop = sync_method(api.stop)
    reset = sync_method(api.reset)
    payload = sync_method(api.payload)
    identify_payload = sync_method(api.identify_payload)
    rebias = sync_method(api.rebias)
    fixtures = sync_method(api.fixtures)
    set_fixtures = sync_method(api.set_fixtures)
    stability = sync_method(api.stability)
    set_collision = sync_method(api.set_collision)
    teach_start = sync_method(api.teach_start)
    teach_stop = sync_method(api.teach_stop)
    taught_paths = sync_method(api.taught_paths)
    taught_path = sync_method(api.taught_path)
    delete_path = sync_method(api.delete_path)
    replay = sync_method(api.replay)
    stop_replay = sync_method(api.stop_replay)
    start_recording = sync_method(api.start_recording)
    stop_recording = sync_method(api.stop_recording)
    recordings = sync_method(api.recordings)
    sim_payload = sync_method(api.sim_payload)
    sim_force = sync_method(api.sim_force)
    sim_wall = sync_method(api.sim_wall)

    def _run(self, call: Call[T]) -> T:
        self._check(call)
        try:
            r = self._http.request(call.method, call.path, json=call.body, headers=self._headers())
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        return self._answer(call, r.status_code, self._body(call, r.status_code, r.json))

    # --- the control lock ---------------------------------------------------------------------------
    def control(self, owner: str = "script", force: bool = False) -> Control:
        """``with console.control(owner="sweep") as arm:``: take the lock (``force``: from whoever holds it),
        keep its lease alive from a thread at a third of ``lease_timeout_s``, give it back at the end (the
        console then disables the arm). A lost lease raises ``LeaseLost`` at the next call."""
        return Control(self, owner, force)

    # --- the state stream ---------------------------------------------------------------------------
    def stream(self, rate_hz: float = 50.0, reconnect_s: float = RECONNECT_S) -> Stream:
        """Typed states at ``rate_hz`` (1-100) over the WebSocket, reconnecting across a console restart
        (``stream.gaps``); ``with console.stream() as s: for state in s: ...``."""
        return Stream(self._stream_core(rate_hz), reconnect_s)

    def wait_until(self, predicate: Predicate, timeout_s: float = 10.0, rate_hz: float = 50.0) -> State:
        """The first streamed state for which ``predicate(state)`` is true; ``WaitTimeout`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        last: State | None = None
        with self.stream(rate_hz) as states:
            for state in states:
                if predicate(state):
                    return state
                last = state
                if time.monotonic() > deadline:
                    break
        raise WaitTimeout(f"{describe(predicate)} did not hold within {timeout_s:g} s", last)

    def settle(self, tol_m: float = SETTLE_TOL_M, window_s: float = SETTLE_WINDOW_S, timeout_s: float = 60.0) -> State:
        """Wait until the hand moved less than ``tol_m`` on every axis over ``window_s`` of loop time."""
        return self.wait_until(Settled(tol_m, window_s), timeout_s)

    # --- recordings ----------------------------------------------------------------------------------
    def record(self, name: str | None = None) -> Recording:
        """``with arm.record("sweep") as rec: ...`` records the block (in control); then ``rec.download(dir)``."""
        return Recording(self, name)

    def download(self, recording_id: str, directory: str | Path = ".") -> Path:
        """Fetch a recording's MCAP file into ``directory``; its path."""
        self._check()
        target = target_path(directory, recording_id)
        tmp = part_path(target)
        call: Call[None] = Call("GET", api.mcap_path(recording_id), lambda _: None)
        try:
            with self._http.stream("GET", call.path, headers=self._headers()) as r:
                if r.status_code >= 400:
                    r.read()
                    self._answer(call, r.status_code, self._body(call, r.status_code, r.json))
                with open(tmp, "wb") as f:
                    for chunk in r.iter_bytes():
                        f.write(chunk)
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        tmp.replace(target)
        return target

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Console:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Control:
    """The ``control()`` block: ``keeper`` (its ``lost`` Event, ``renewals``) once entered."""

    def __init__(self, console: Console, owner: str, force: bool) -> None:
        self.console, self.owner, self.force = console, owner, force

    @property
    def keeper(self) -> Any:
        return self.console.keeper

    def __enter__(self) -> Console:
        c = self.console
        c._in_control()
        timeout_s = c.config().lease_timeout_s
        c._begin_control(c._run(api.acquire(self.owner, self.force)), timeout_s)
        return c

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        c = self.console
        try:
            lost = c._end_control()
            if lost:
                if kind is None:
                    raise LeaseLost("the control lock was lost before the end of the control() block")
                return
            try:
                c._run(api.release())
            except ConsoleError:
                if kind is None:
                    raise
        finally:
            c._forget_lease()


class Recording:
    """A recording started by ``record()``: ``id``, ``info`` (as last answered), ``stop()``, ``download()``."""

    def __init__(self, console: Console, name: str | None) -> None:
        self.console, self.name = console, name
        self.info: RecordingInfo | None = None

    @property
    def id(self) -> str:
        if self.info is None:
            raise RuntimeError("the recording has not started: use it as `with console.record(name) as rec:`")
        return self.info.id

    def stop(self) -> RecordingInfo:
        """Stop it (once; later calls return what the console said)."""
        if self.info is not None and self.info.running:
            self.info = self.console.stop_recording(self.info.id)
        assert self.info is not None
        return self.info

    def download(self, directory: str | Path = ".") -> Path:
        """Its MCAP file in ``directory`` (stop it first for a complete file)."""
        return self.console.download(self.id, directory)

    def __enter__(self) -> Recording:
        self.info = self.console.start_recording(self.name)
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        try:
            self.stop()
        except ConsoleError:
            if kind is None:
                raise
