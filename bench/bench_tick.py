"""Benchmark: where one served control tick's time goes, stage by stage, for both force sources.

Builds the loop as the control process does (``build_loop`` over the simulated WorkPartner arm at 1 kHz, the defaults:
cross-check on with the sensor, stability guard on, plus one keep-out plane and the shared-memory I/O of
``ControlIO``), enables follow and pushes the hand 10 N in turn along each axis (0.8 s on, 0.6 s off), and times each
stage of every tick by wrapping it (``perf_counter``; thread CPU time costs a system call of ~1.4 us here): the loop's
stages (``STAGES``: poll, arm read, controller, guard, arm command, publish) and the controller's inner ones
(``PROBES``; one the controller does not have is skipped, so the same bench runs on older code). Prints each stage's
median and p99 [us] and its median's share of the 1 ms period.
Usage: ``.venv/bin/python bench/bench_tick.py [--seconds S] [--source sensor|current|both]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from controller.types import ControlRequest, ModeCommand

try:  # the code before issue 19 moved the command values out of controller.types (the bench runs on both)
    from controller.types import ArmCommand, FixturePlane, FixturesConfig  # type: ignore[attr-defined]
except ImportError:
    from controller.commands import ArmCommand, FixturePlane, FixturesConfig
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce
from server.control.build import build_loop
from server.control.io import ControlIO
from server.ipc import bus
from server.settings import load_settings

#: The loop's stages: (label, attribute path from the loop to the callable).
STAGES: tuple[tuple[str, str], ...] = (
    ("poll", "io.poll"),
    ("arm read", "arm.read"),
    ("controller", "controller.step"),
    ("guard", "guard.check"),
    ("arm command", "arm.command"),
    ("publish", "io.publish"),
)
#: The controller's inner stages: (label, attribute paths from the controller to a callable, the first that exists:
#: today's names, then those before the tick was made lean). A stage the controller has under neither is skipped.
PROBES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("force estimate (sensor)", ("_force.sensor.update", "_sensor.update")),
    ("force estimate (currents)", ("_force.current.update", "_current.update")),
    ("cross-check", ("_force.cross.update", "_cross.update")),
    ("kinematics (FK + J)", ("arm.position_and_jacobian",)),
    ("stability guard", ("_guard.observe", "_stability.observe")),
    ("fixtures", ("_fixtures.add_force",)),
    ("admittance", ("_adm.advance", "_adm.step")),
    ("workspace, IK, speed limit", ("_reach.joints",)),
)
PUSHES_N = (
    (10.0, 0.0, 0.0),
    (0.0, 10.0, 0.0),
    (0.0, 0.0, 10.0),
    (-10.0, 0.0, 0.0),
    (0.0, -10.0, 0.0),
    (0.0, 0.0, -10.0),
)


def _resolve(root: object, path: str) -> tuple[object, str] | None:
    *parents, name = path.split(".")
    obj: Any = root
    for p in parents:
        obj = getattr(obj, p, None)
        if obj is None:
            return None
    return (obj, name) if callable(getattr(obj, name, None)) else None


def _wrap(owner: object, name: str, sink: list[int]) -> None:
    inner: Callable[..., Any] = getattr(owner, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter_ns()
        try:
            return inner(*args, **kwargs)
        finally:
            sink[0] += time.perf_counter_ns() - t0

    setattr(owner, name, timed)


def run(source: str, seconds: float) -> dict[str, np.ndarray]:
    """Per-tick time [us] of each stage and of the whole tick, over ``seconds`` of the scenario."""
    with tempfile.TemporaryDirectory() as tmp:
        settings = load_settings(None, realtime=False, force_source=source, recordings_dir=tmp)
        arm = SimArm(workpartner_description())
        loop = build_loop(settings, arm)
        loop.paced = False  # ticked here: no wall-clock watchdog or overrun fault
        instance = f"benchtick{os.getpid()}{source}"
        loop.io = ControlIO(bus.open_node(), instance, os.getpid(), world_state=loop.world_state, clock=time.monotonic)
        loop.submit(FixturesConfig(planes=(FixturePlane((0.0, 0.0, -0.3), (0.0, 0.0, 1.0)),)))
        loop.run_ticks(100)
        loop.submit(ArmCommand("enable"))
        loop.submit(ControlRequest(mode=ModeCommand("follow")))
        loop.run_ticks(200)
        probes: dict[str, list[int]] = {}
        for label, paths in (*((label, (path,)) for label, path in STAGES), *PROBES):
            root = loop if (label, paths[0]) in STAGES else loop.controller
            found = next((f for f in map(lambda path: _resolve(root, path), paths) if f is not None), None)
            if found is not None:
                probes[label] = [0]
                _wrap(*found, probes[label])
        n = round(seconds * loop.rate_hz)
        rows = {name: np.empty(n) for name in (*probes, "whole tick")}
        for k in range(n):
            phase = k % 1400
            if phase == 0:
                force = PUSHES_N[(k // 1400) % len(PUSHES_N)]
                loop.submit(ExternalForce(force, start_s=0.0, duration_s=None))
            elif phase == 800:
                loop.submit(ExternalForce((0.0, 0.0, 0.0)))
            for sink in probes.values():
                sink[0] = 0
            t0 = time.perf_counter_ns()
            loop.tick()
            rows["whole tick"][k] = (time.perf_counter_ns() - t0) / 1e3
            for label, sink in probes.items():
                rows[label][k] = sink[0] / 1e3
        faults = [f.code for f in loop.latest().faults]  # type: ignore[union-attr]
        if faults:
            raise SystemExit(f"the scenario faulted ({source}): {faults}")
        return rows


def print_table(source: str, rows: dict[str, np.ndarray], period_us: float = 1000.0) -> None:
    print(f"\n{source}: {len(rows['whole tick'])} ticks")
    print(f"{'stage':28s} {'median us':>10s} {'p99 us':>9s} {'share':>7s}")
    for name, v in rows.items():
        if name == "whole tick":
            print("-" * 57)
        med, p99 = float(np.median(v)), float(np.percentile(v, 99))
        print(f"{name:28s} {med:10.1f} {p99:9.1f} {med / period_us:7.1%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--source", choices=("sensor", "current", "both"), default="both")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall time per tick: medians are robust to")
    print("the machine's noise, p99s are not; the inner stages are part of 'controller', each wrapper adds ~0.2 us)")
    for source in ("sensor", "current") if args.source == "both" else (args.source,):
        print_table(source, run(source, args.seconds))


if __name__ == "__main__":
    main()
