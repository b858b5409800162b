"""Test support for the Python client (``client/``): a served console, the loop's clock, a taught path."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from serve_process import ServeProcess
from server_support import TOKEN
from wpconsole_client import Console
from wpconsole_client.types import State, TaughtPath

#: Three pushes taught in follow (as tests/test_teach_replay.py): -x, +y, +z, 8 N for 0.5 s each.
PUSHES_N = ((-8.0, 0.0, 0.0), (0.0, 8.0, 0.0), (0.0, 0.0, 8.0))
PUSH_S = 0.5
COAST_S = 0.15


def served_console(
    tmp: Path, *, lease_timeout_s: float | None = None, console_timeout_s: float | None = 5.0
) -> Iterator[ServeProcess]:
    """``wpconsole serve`` (sim) for a test module; ``lease_timeout_s`` None keeps the real 5 s lease, which
    the client's keep-alive must hold (``console_timeout_s`` None: the real 0.5 s, ``ServeProcess`` says why
    5 s otherwise). Every process it started must end with it (``kill()`` checks)."""
    p = ServeProcess(tmp, "--watchdog-s", "5", lease_timeout_s=lease_timeout_s, console_timeout_s=console_timeout_s)
    try:
        yield p
    finally:
        p.kill()


def console(p: ServeProcess, token: str | None = TOKEN) -> Console:
    return Console(p.url, token)


def after_loop_s(c: Console, dt_s: float, timeout_s: float = 60.0) -> State:
    """The first streamed state ``dt_s`` of the loop's time after now (an event of the sim clock)."""
    t0 = c.state().t_s
    assert t0 is not None
    return c.wait_until(lambda s: s.t_s is not None and s.t_s >= t0 + dt_s, timeout_s)


def teach_three_pushes(arm: Console, name: str = "three pushes", min_duration_s: float = 0.0) -> TaughtPath:
    """Teach a path in follow on the simulated arm (enabled), at least ``min_duration_s`` long."""
    arm.mode("follow")
    path_id = arm.teach_start(name).id
    t0 = arm.state().t_s
    for f in PUSHES_N:
        arm.sim_force(f, duration_s=PUSH_S)
        after_loop_s(arm, PUSH_S + COAST_S)
    assert t0 is not None
    arm.wait_until(lambda s: s.t_s is not None and s.t_s >= t0 + min_duration_s, 60.0 + min_duration_s)
    path = arm.teach_stop()
    assert path.id == path_id and path.samples > 50, path
    return path
