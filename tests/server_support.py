"""Test support: the real uvicorn server on an ephemeral port, in-process, over a real Runtime."""

from __future__ import annotations

import contextlib
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import uvicorn

from server.console.app import create_app
from server.console.ws import BoundedWebSocketProtocol
from server.inprocess import Runtime, build_runtime
from server.settings import Settings

TOKEN = "test-operator-token-0123456789"
#: The served loop's watchdog in server tests [s].
WATCHDOG_S = 5.0
#: Consecutive overruns that fault the served loop in server tests: an in-process loop shares its GIL with the
#: HTTP server and the test, and a soak run on a loaded 2-core machine overran the real default (100 ticks) in a
#: test about something else. ``test_safety_promises::test_sustained_overruns_fault`` proves the default trips.
OVERRUN_FAULT_AFTER = 5000


@dataclass
class Served:
    runtime: Runtime
    url: str
    port: int
    client: httpx.Client

    def auth(self, lease: str | None = None) -> dict[str, str]:
        h = {"Authorization": f"Bearer {TOKEN}"}
        if lease is not None:
            h["X-Control-Lease"] = lease
        return h

    def acquire(self, owner: str = "tester", force: bool = True) -> str:
        r = self.client.post("/api/control/acquire", json={"owner": owner, "force": force}, headers=self.auth())
        assert r.status_code == 200, r.text
        lease: str = r.json()["lease"]
        return lease

    def state(self) -> dict:  # type: ignore[type-arg]
        r = self.client.get("/api/state")
        assert r.status_code == 200, r.text
        return r.json()  # type: ignore[no-any-return]

    def after_sim_s(self, dt_s: float, timeout_s: float = 60.0) -> dict:  # type: ignore[type-arg]
        """The state once the loop's clock has advanced ``dt_s`` [s] (not wall time: a loaded machine lags)."""
        t0 = self.state()["t_s"]
        st = wait_for(lambda: (s := self.state())["t_s"] >= t0 + dt_s and s, timeout_s)
        assert st, f"the loop's clock did not advance {dt_s} s in {timeout_s} s"
        return st  # type: ignore[no-any-return]


@contextlib.contextmanager
def serve(**settings: object) -> Iterator[Served]:
    """A started Runtime behind uvicorn on 127.0.0.1:<ephemeral>; shut down on exit. The loop's watchdog is
    ``WATCHDOG_S`` and its overrun limit ``OVERRUN_FAULT_AFTER`` unless given: a loaded 2-core CI stalls threads
    for more than the default 0.25 s
    (tests/test_watchdog_default.py proves that default trips). ``recordings_dir`` (and with it the taught paths
    and the persisted fixtures) is a fresh temporary directory unless given: no test sees another's settings."""
    settings.setdefault("watchdog_s", WATCHDOG_S)
    settings.setdefault("overrun_fault_after", OVERRUN_FAULT_AFTER)
    with tempfile.TemporaryDirectory(prefix="wpconsole-test-") as scratch:
        settings.setdefault("recordings_dir", Path(scratch))
        with _serve(settings) as served:
            yield served


@contextlib.contextmanager
def _serve(settings: dict[str, object]) -> Iterator[Served]:
    s = Settings(token=TOKEN, viser=False, **settings)  # type: ignore[arg-type]
    runtime = build_runtime(s)
    runtime.start()
    # Keep-alive 60 s, not uvicorn's 5: a test that waits about 5 s between two requests (a loaded machine) could
    # send its next one on the connection the server was closing ("Server disconnected", a soak run).
    config = uvicorn.Config(
        create_app(runtime),
        host="127.0.0.1",
        port=0,
        log_level="warning",
        ws=BoundedWebSocketProtocol,
        timeout_keep_alive=60,
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20.0
        while not server.started:
            assert time.monotonic() < deadline, "uvicorn did not start"
            assert thread.is_alive(), "uvicorn exited"
            time.sleep(0.01)
        port = server.servers[0].sockets[0].getsockname()[1]
        url = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=url, timeout=10.0) as client:
            yield Served(runtime, url, port, client)
    finally:
        server.should_exit = True
        thread.join(10.0)
        runtime.shutdown()


def wait_until(predicate, timeout_s: float, poll_s: float = 0.02):  # type: ignore[no-untyped-def]
    """Poll ``predicate`` until truthy or the deadline; returns (its last value, seconds waited)."""
    t0 = time.monotonic()
    while True:
        v = predicate()
        if v or time.monotonic() - t0 > timeout_s:
            return v, time.monotonic() - t0
        time.sleep(poll_s)


def wait_for(predicate, timeout_s: float, poll_s: float = 0.02):  # type: ignore[no-untyped-def]
    """Poll ``predicate`` until it returns a truthy value or the deadline passes (returns the last value)."""
    return wait_until(predicate, timeout_s, poll_s)[0]
