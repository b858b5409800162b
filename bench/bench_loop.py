"""Served control loop on the simulated arm: achieved rate, period p99, overruns (issue 3 bench).

Runs the real ``ControlLoop`` thread (paced, absolute deadlines) over ``SimArm`` + ``Controller`` for
``--seconds`` and times every ``arm.command()`` call (the tick's sync point) with ``perf_counter``.
Goal: period p99 < 1.5 ms and < 0.1 % overruns at 1 kHz on an otherwise idle machine.
``--record`` also runs the MCAP recorder (every tick) and reports its sample count and drops.

    .venv/bin/python bench/bench_loop.py [--seconds 60] [--rate-hz 1000] [--switch-interval-ms 0.5] [--record]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from controller import Controller
from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from controller.types import ControlRequest, ControlStatus, ModeCommand
from hardware.backends import open_backend
from server.control.loop import ControlLoop
from server.recorder.recordings import Recordings


def environment_floor(rate_hz: float, rt_priority: int, seconds: float = 5.0) -> str:
    """The same pacing with no work at all, in a thread of its own: what the machine itself allows.

    On these VMs an empty SCHED_FIFO sleep loop at 1 kHz already shows ~1 % periods over 1.5 x and
    stalls of tens of ms (vCPU scheduling), which bounds every loop figure below.
    """
    out: list[float] = []

    def run() -> None:
        if rt_priority:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        period, nxt = 1.0 / rate_hz, time.perf_counter()
        for _ in range(round(seconds * rate_hz)):
            nxt += period
            d = nxt - time.perf_counter()
            if d > 0:
                time.sleep(d)
            out.append(time.perf_counter())

    t = threading.Thread(target=run)
    t.start()
    t.join()
    p = np.diff(np.array(out)) * 1e3
    late = 100 * float(np.mean(p > 1.5e3 / rate_hz))
    return f"p99 {np.percentile(p, 99):.3f} ms, max {p.max():.1f} ms, periods > 1.5 x {late:.2f} %"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    ap.add_argument("--backend", default="sim", choices=("sim", "ideal"))
    ap.add_argument("--switch-interval-ms", type=float, default=0.5, help="sys.setswitchinterval (CPython default 5)")
    ap.add_argument("--record", action="store_true", help="also record every tick to MCAP")
    ap.add_argument("--rt-priority", type=int, default=10, help="SCHED_FIFO priority of the loop thread (0: none)")
    args = ap.parse_args()
    sys.setswitchinterval(args.switch_interval_ms / 1e3)

    floor = environment_floor(args.rate_hz, args.rt_priority)
    arm = open_backend(args.backend, "workpartner", args.rate_hz)
    stamps: list[float] = []
    command = arm.command
    clock = time.perf_counter

    def timed_command(q: np.ndarray) -> None:
        stamps.append(clock())
        command(q)

    arm.command = timed_command  # type: ignore[method-assign,assignment]
    loop = ControlLoop(
        arm,
        Controller(ArmModel.from_description(arm.description)),
        rate_hz=args.rate_hz,
        backend=args.backend,
        rt_priority=args.rt_priority or None,
    )
    recs = None
    if args.record:
        recs = Recordings(Path(tempfile.mkdtemp(prefix="bench-loop-")), loop, lambda: ControlStatus(held=False))
    loop.start()
    loop.submit(ArmCommand("enable")).result(timeout=5)
    loop.submit(ControlRequest(mode=ModeCommand("follow"))).result(timeout=5)
    rec = recs.start("bench") if recs else None
    n0 = len(stamps)
    t_end = time.monotonic() + args.seconds
    while time.monotonic() < t_end:
        time.sleep(0.2)
    loop.stop()
    if recs is not None and rec is not None:
        recs.stop(rec.id)
    snap = loop.latest()
    arm.close()

    t = np.array(stamps[n0:])
    period_ms = np.diff(t) * 1e3
    nominal_ms = 1e3 / args.rate_hz
    stats = loop.stats
    total = stats.ticks
    print(
        f"served loop, {args.backend} arm, {args.rate_hz:g} Hz, {args.seconds:g} s, "
        f"switch interval {args.switch_interval_ms} ms"
    )
    print(f"  empty loop (floor)   {floor}")
    rt = loop.rt_error or (f"priority {loop.rt_priority}" if loop.rt_priority else "off (normal scheduling)")
    print(f"  SCHED_FIFO           {rt}")
    print(f"  ticks                {len(t)}  (expected {args.seconds * args.rate_hz:.0f})")
    print(f"  achieved rate        {(len(t) - 1) / (t[-1] - t[0]):.1f} Hz")
    print(f"  period mean          {period_ms.mean():.4f} ms")
    p50, p99, p999 = (float(x) for x in np.percentile(period_ms, [50, 99, 99.9]))
    print(f"  period p50/p99/p99.9 {p50:.3f} / {p99:.3f} / {p999:.3f} ms")
    print(f"  period max           {period_ms.max():.3f} ms")
    late = period_ms > 1.5 * nominal_ms
    print(f"  jitter (std)         {period_ms.std():.4f} ms")
    print(f"  periods > 1.5 x      {int(np.sum(late))} ({100 * np.mean(late):.3f} %)")
    print(f"  tick compute p99     {stats.tick_p99_ms:.3f} ms (last {min(total, 2000)} ticks)")
    print(f"  overruns (loop)      {stats.overruns} of {total} ({100 * stats.overruns / max(total, 1):.3f} %)")
    if snap is not None and snap.faults:
        print(f"  faults               {[f.code for f in snap.faults]}")
    info = recs.get(rec.id) if recs is not None and rec is not None else None
    path = recs.mcap_path(info.id) if recs is not None and info is not None else None
    if info is not None and path is not None:
        print(f"  recorder             {info.samples} samples, {info.drops} drops, {path.stat().st_size / 1e6:.1f} MB")
    ok = p99 < 1.5 * nominal_ms and stats.overruns / max(total, 1) < 0.001
    print(f"  goal (p99 < {1.5 * nominal_ms:.2f} ms, < 0.1 % overruns): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
