"""The work of one control tick, counted (issue 20): a feature that adds per-tick work fails here, in the open.

Counts Python-level calls (``sys.setprofile`` 'call' events: Python functions; 'c_call': builtin functions and
methods such as ``np.zeros``, ``ndarray.copy``, ``float``) per tick, in one fixed, warmed-up situation: the
served loop as tests/golden_scenario.py builds it (default settings: the wrist sensor's cross-check, the
stability guard; plus one keep-out plane as in the issue's measurements), enabled, follow mode, ``SETTLE_TICKS``
at rest (the sensor tared, the drives settled for the force from currents), then a steady (6, 4, 3) N push for
``WARMUP_TICKS`` (the set-point moving: IK work every tick). Then each stage is counted over its own
``WINDOW_TICKS`` consecutive ticks, the push still on: ``Controller.step``, the simulated arm's ``command(q)`` +
``read()``, and the whole ``ControlLoop.tick`` (its window holds one of the loop's timing-statistics ticks,
``server.control.timing.STATS_EVERY``).

The counts depend on the code path only: the run is deterministic (fixed seed, unpaced loop), the collector is
off while counting, nothing counted reads the clock's value in a branch that calls anything. Not counted:
ufunc calls (``np.add``, ``np.sqrt`` ...) and operators on arrays (``a + b``, ``a @ b``): CPython 3.11 reports
no call event for them (they are not builtin functions); their cost shows in bench/.

A budget is the count per tick (mean over the window) this code may reach; the failure prints the count, the
budget, the stage, the ten callees called most and the ten functions with the most calls inside them (where a
new ``np.allclose`` shows: 48 calls). Adding work? Decide in the open whether the budget rises; cutting work?
Lower the budget to the new count plus about 5 %. With 5 % of headroom a single call to a builtin slips through,
a numpy helper does not (``np.linalg.norm``: 9 calls; the step's headroom is 5 calls, the whole tick's about 8).
"""

from __future__ import annotations

import functools
import gc
import itertools
import sys
import tempfile
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import CodeType, FrameType
from typing import Any

import golden_scenario as g
import numpy as np
import pytest

from controller.commands import ArmCommand, FixturesConfig
from controller.types import ControlRequest, ModeCommand
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce
from server.control.build import build_loop

# Budgets: calls per tick (mean over WINDOW_TICKS), set to the counts measured at 678346e plus about 5 % (each
# comment: that count, what made it, earlier counts; fc9b444 is the tick before issue 20).
#: Controller.step, wrist sensor: sensor force, cross-check (current observer too), fixtures, stability, law, IK.
STEP_SENSOR_CALLS = 97  # 92.0: both force estimates, hand position, limits' and state's tests in C; fc9b444: 260.0
#: Controller.step, force from currents: momentum observer and friction band instead of the sensor.
STEP_CURRENT_CALLS = 84  # 80.2: the same (91.2 before the force from currents' one call); fc9b444: 236.9
#: SimArm.command + read: drives, physics sub-steps (dynamics, world forces), sensor and current readout.
SIM_SENSOR_CALLS = 24  # 22.0: a following period in one C call (hardware.sim._kernel.follow); 49.0; fc9b444: 113.0
#: The same arm under the force from currents (it differs only by the motion the controller drives it through).
SIM_CURRENT_CALLS = 24  # 22.0: the period, its outputs and the readout in C; 49.0 before; fc9b444: 113.7
#: ControlLoop.tick, wrist sensor: inbox, read, Controller.step, guard, command, timing, snapshot.
TICK_SENSOR_CALLS = 164  # 156.6 (step 92.0, sim 22.0); 171.6 at 8a00fed; 244.6 earlier; fc9b444: 438.0
#: ControlLoop.tick, force from currents.
TICK_CURRENT_CALLS = 153  # 145.5 (step 80.2, sim 22.0); 156.5 at 8a00fed; 227.0 earlier; fc9b444: 414.7

BUDGETS = {
    ("Controller.step", "sensor"): STEP_SENSOR_CALLS,
    ("Controller.step", "current"): STEP_CURRENT_CALLS,
    ("SimArm.command + read", "sensor"): SIM_SENSOR_CALLS,
    ("SimArm.command + read", "current"): SIM_CURRENT_CALLS,
    ("ControlLoop.tick", "sensor"): TICK_SENSOR_CALLS,
    ("ControlLoop.tick", "current"): TICK_CURRENT_CALLS,
}
STAGES = ("Controller.step", "SimArm.command + read", "ControlLoop.tick")
#: Ticks before the push (the sensor's tare, the drives' settling for the force from currents), then pushed.
SETTLE_TICKS = 400
WARMUP_TICKS = 200
WINDOW_TICKS = 100
PUSH_N = (6.0, 4.0, 3.0)


class CallCounter:
    """A ``sys.setprofile`` function counting 'call' events by code object and 'c_call' events by name, and for
    each Python function the calls made inside it (its whole subtree: where new work hides)."""

    def __init__(self) -> None:
        self.calls: Counter[CodeType | str] = Counter()
        self.inside: Counter[CodeType] = Counter()
        self.roots: set[CodeType] = set()  # the counted stage's own function(s)
        self._open: Counter[CodeType] = Counter()  # the Python frames open now (recursion counted once)
        self._stack: list[CodeType] = []

    def __call__(self, frame: FrameType, event: str, arg: Any) -> None:
        if event == "call":
            code = frame.f_code
            self._count(code)
            if not self._stack:
                self.roots.add(code)
            self._stack.append(code)
            self._open[code] += 1
        elif event == "return" and self._stack:
            code = self._stack.pop()
            self._open[code] -= 1
            if not self._open[code]:
                del self._open[code]
        elif event == "c_call":
            name = getattr(arg, "__qualname__", None) or repr(arg)
            if name != "setprofile":  # the counter's own switch-off
                self._count(name)

    def _count(self, key: CodeType | str) -> None:
        self.calls[key] += 1
        for code in self._open:
            self.inside[code] += 1

    @property
    def total(self) -> int:
        return sum(self.calls.values())

    def top(self, n: int, per: int) -> list[tuple[str, float]]:
        """The ``n`` callees called most, with their calls per tick (``per`` ticks counted)."""
        return [(_callee(k), c / per) for k, c in self.calls.most_common(n)]

    def top_inside(self, n: int, per: int) -> list[tuple[str, float]]:
        """The ``n`` functions with the most calls inside them (the stage's own function left out), per tick."""
        ranked = [(k, c) for k, c in self.inside.most_common() if k not in self.roots][:n]
        return [(_callee(k), c / per) for k, c in ranked]


def _callee(key: CodeType | str) -> str:
    if isinstance(key, str):
        return f"{key} (builtin)"
    path = Path(key.co_filename)
    return f"{key.co_qualname} ({path.parent.name}/{path.name}:{key.co_firstlineno})"


def counted(fn: Callable[..., Any], counter: CallCounter) -> Callable[..., Any]:
    """``fn`` with every call inside it counted by ``counter``."""

    def run(*args: Any, **kwargs: Any) -> Any:
        sys.setprofile(counter)
        try:
            return fn(*args, **kwargs)
        finally:
            sys.setprofile(None)

    return run


@contextmanager
def no_collector() -> Iterator[None]:
    """The garbage collector off (collected first), so no collection's callbacks land in a count."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def count_stages(source: str) -> dict[str, CallCounter]:
    """stage -> its counter over WINDOW_TICKS ticks, after the warm-up (module doc); a fresh loop each call."""
    with tempfile.TemporaryDirectory(prefix="wpconsole-tickwork-") as tmp:
        arm = SimArm(workpartner_description(), control_period_s=g.PERIOD_S, seed=g.SEED)
        try:
            loop = build_loop(g.settings(source, tmp), arm)
            loop.paced = False
            # The loop's clock times its stages and decides whether it is over budget (server/control/budget.py):
            # on the wall clock a profiled, loaded tick could take the over-budget branch in one run and not in
            # another. A clock that advances 10 us per reading makes every run take the same path.
            readings = itertools.count()
            loop.clock = lambda: next(readings) * 1e-5
            setup = (
                ArmCommand("enable"),
                FixturesConfig(planes=(g.FLOOR,)),
                ControlRequest(mode=ModeCommand("follow")),
            )
            for cmd in setup:
                fut = loop.submit(cmd)
                loop.tick()
                assert fut.exception(timeout=0) is None, f"{cmd} refused: {fut.exception(timeout=0)}"
            start = loop.run_ticks(SETTLE_TICKS)
            assert start is not None
            loop.submit(ExternalForce(PUSH_N, start_s=float(arm.read().t_s)))
            loop.run_ticks(WARMUP_TICKS)
            out = {stage: CallCounter() for stage in STAGES}
            with no_collector():
                step = loop.controller.step
                loop.controller.step = counted(step, out["Controller.step"])  # type: ignore[method-assign]
                loop.run_ticks(WINDOW_TICKS)
                del loop.controller.step
                arm.command = counted(arm.command, out["SimArm.command + read"])  # type: ignore[method-assign]
                arm.read = counted(arm.read, out["SimArm.command + read"])  # type: ignore[method-assign]
                loop.run_ticks(WINDOW_TICKS)
                del arm.command, arm.read
                tick = counted(loop.tick, out["ControlLoop.tick"])
                for _ in range(WINDOW_TICKS):
                    tick()
            snap = loop.latest()
            assert snap is not None and snap.enabled and not snap.faults, "the counted situation must run fault-free"
            moved_m = float(np.linalg.norm(snap.step.setpoint_m - start.step.setpoint_m))
            assert moved_m > 0.01, f"the push must move the set-point while counting (moved {moved_m:.4f} m)"
            return out
        finally:
            arm.close()


@functools.cache
def counts(source: str) -> dict[str, CallCounter]:
    return count_stages(source)


@pytest.mark.parametrize("source", g.FORCE_SOURCES)
@pytest.mark.parametrize("stage", STAGES)
def test_tick_work_within_budget(stage: str, source: str) -> None:
    counter = counts(source)[stage]
    per_tick = counter.total / WINDOW_TICKS
    budget = BUDGETS[(stage, source)]
    top = "\n".join(f"  {n:9.2f}  {name}" for name, n in counter.top(10, WINDOW_TICKS))
    inside = "\n".join(f"  {n:9.2f}  {name}" for name, n in counter.top_inside(10, WINDOW_TICKS))
    assert per_tick <= budget, (
        f"{stage} ({source}): {per_tick:.2f} calls per tick over the budget of {budget} (tests/test_tick_work.py)."
        f"\nThe 10 callees called most, calls per tick:\n{top}"
        f"\nThe 10 functions with the most calls inside them, per tick:\n{inside}"
    )


@pytest.mark.parametrize("source", g.FORCE_SOURCES)
def test_the_count_is_deterministic(source: str) -> None:
    """A fresh loop counts exactly the same calls, callee by callee."""
    again = count_stages(source)
    for stage in STAGES:
        assert again[stage].calls == counts(source)[stage].calls, stage
