"""Benchmark: five emulated Elmo drives (can-sim, WorkPartner) at 250 Hz on python-can's virtual bus.

In one run: a wall-clock-paced loop (read -> small sine set-point -> command) runs steady for ``--seconds``,
then ``--cycles`` (20) enable/disable/stop/reset cycles, each state change walked in the ticks. An observer
bus counts every frame. Prints for both phases the SYNC interval (median, p99, max), the late fraction
(intervals over 1.5 periods) and how often a SYNC went out more than half a period after its wall-clock slot
(the driver never sends two SYNCs closer than a period, so one stall keeps later ones behind), their p99
ratio, the SDO frames after start-up (0), and for the steady phase the achieved rate, frames per second by
kind and the bus load on a 1 Mbit/s bus from worst-case frame lengths (stuff bits included).
Goal: 250 Hz, < 1 % late in both phases, no SDO, < 60 % load.

    .venv/bin/python bench/bench_can.py [--seconds 10] [--cycles 20] [--rate 250] [--bitrate 1000000]
"""

from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hardware.base import ArmState
from hardware.description import workpartner_description
from hardware.elmo import ElmoArm, open_can_sim
from hardware.elmo.cansim import new_channel_name
from hardware.elmo.objects import frame_bits_worst_case


class _Counter(can.Listener):
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_kind: collections.Counter[str] = collections.Counter()
        self.bits = 0
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        cid = msg.arbitration_id
        kind = {0x000: "NMT", 0x080: "SYNC"}.get(cid) or {
            0x080: "EMCY",
            0x180: "TPDO1",
            0x380: "TPDO3",
            0x200: "RPDO1",
            0x580: "SDO",
            0x600: "SDO",
            0x700: "heartbeat",
        }.get(cid & 0x780, "other")
        with self.lock:
            self.by_kind[kind] += 1
            self.frames += 1
            self.bits += frame_bits_worst_case(msg.dlc)

    def snapshot(self) -> tuple[int, int, collections.Counter[str]]:
        with self.lock:
            return self.frames, self.bits, collections.Counter(self.by_kind)


class _Paced:
    """A wall-clock-paced loop over the arm: read -> small sine set-point -> command, SYNC times recorded."""

    def __init__(self, arm: ElmoArm, rate_hz: float) -> None:
        self.arm = arm
        self.period = 1.0 / rate_hz
        self.q0 = arm.read().q_rad.copy()
        self.amp = np.array([0.05, 0.05, 0.05, 0.05, 0.1])
        self.slot = time.perf_counter()
        self.sync_t: list[float] = []
        self.late = 0

    def tick(self) -> ArmState:
        now = time.perf_counter()
        if self.slot > now:
            time.sleep(self.slot - now)
        s = self.arm.read()
        self.arm.command(self.q0 + self.amp * np.sin(2 * np.pi * 0.2 * s.t_s) if s.enabled else s.q_rad)
        sent = time.perf_counter()
        self.sync_t.append(sent)
        if sent - self.slot > 0.5 * self.period:
            self.late += 1
        self.slot += self.period
        if sent - self.slot > self.period:  # fell a whole slot behind: do not burst to catch up
            self.slot = sent
        return s

    def until(self, cond: Callable[[ArmState], bool], what: str) -> None:
        for _ in range(round(1.5 / self.period)):
            if cond(self.tick()):
                return
        raise RuntimeError(f"{what} not reached within 1.5 s: {self.arm.read().faults}")


def _cycles(loop: _Paced, n: int) -> None:
    """``n`` x (enable, hold 0.1 s, disable, enable, stop, reset): the state changes walked in the ticks."""
    arm = loop.arm
    hold = round(0.1 / loop.period)
    for _ in range(n):
        arm.enable()
        loop.until(lambda s: s.enabled, "enabled")
        for _ in range(hold):
            loop.tick()
        arm.disable()
        loop.until(lambda s: not s.enabled, "disabled")
        arm.enable()
        loop.until(lambda s: s.enabled, "enabled")
        arm.stop()
        loop.tick()
        arm.reset()
        loop.until(lambda s: not s.stopped, "reset")


def _late_fraction(sync_t: list[float], period: float) -> float:
    """Fraction of SYNC intervals longer than 1.5 periods (a SYNC more than half a period late)."""
    return float(np.mean(np.diff(np.array(sync_t)) > 1.5 * period))


def _intervals(label: str, sync_t: list[float], behind: int, period: float) -> str:
    dt = np.diff(np.array(sync_t)) * 1e3
    return (
        f"  {label:<22} {len(sync_t):5d} SYNCs  interval median {np.median(dt):.3f}  p99 {np.percentile(dt, 99):.3f}"
        f"  max {dt.max():.3f} ms (target {1e3 * period:.3f}); late (> 1.5 T) "
        f"{100.0 * _late_fraction(sync_t, period):.2f} %; behind the wall-clock slot (> T/2) "
        f"{100.0 * behind / len(sync_t):.1f} %"
    )


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="steady-state duration")
    p.add_argument("--cycles", type=int, default=20, help="enable/disable/stop/reset cycles")
    p.add_argument("--rate", type=float, default=250.0)
    p.add_argument("--bitrate", type=float, default=1_000_000.0)
    args = p.parse_args(argv)
    period = 1.0 / args.rate
    chan = new_channel_name()
    observer = can.Bus(interface="virtual", channel=chan)
    counter = _Counter()
    arm = open_can_sim(workpartner_description(), sync_rate_hz=args.rate, channel=chan)
    notifier = can.Notifier(observer, [counter], timeout=0.05)
    try:
        arm.enable()
        steady = _Paced(arm, args.rate)
        steady.until(lambda s: s.enabled, "enabled")
        steady.sync_t.clear()
        steady.late = 0
        n = round(args.seconds * args.rate)
        f0, b0, k0 = counter.snapshot()
        t_start = time.perf_counter()
        for _ in range(n):
            steady.tick()
        elapsed = time.perf_counter() - t_start
        f1, b1, k1 = counter.snapshot()
        walking = _Paced(arm, args.rate)
        _cycles(walking, args.cycles)
        final = arm.read()
        sdo_after = counter.snapshot()[2]["SDO"] - k0["SDO"]
    finally:
        arm.close()
        notifier.stop()
        observer.shutdown()
    frames = f1 - f0
    kinds = k1 - k0
    load = (b1 - b0) / elapsed / args.bitrate
    print(f"can-sim, 5 emulated drives, {args.rate:g} Hz target, virtual bus, one run")
    print(f"  steady cycles          {n}  in {elapsed:.2f} s -> {n / elapsed:.1f} Hz achieved")
    print(_intervals("steady state", steady.sync_t, steady.late, period))
    print(_intervals(f"{args.cycles} state-change cycles", walking.sync_t, walking.late, period))
    p99_ratio = np.percentile(np.diff(walking.sync_t), 99) / np.percentile(np.diff(steady.sync_t), 99)
    print(f"  p99 ratio cycles/steady {p99_ratio:.2f};  SDO frames after start-up: {sdo_after}")
    print(f"  frames (steady)        {frames}  -> {frames / elapsed:.0f} frames/s")
    for k, v in sorted(kinds.items()):
        print(f"    {k:<10} {v / elapsed:8.1f} /s")
    print(f"  bus load @ {args.bitrate / 1e6:g} Mbit/s  {100.0 * load:.1f} % (worst-case frame bits)")
    print(f"  faults at the end      {[f.code for f in final.faults] or 'none'}; enabled {final.enabled}")
    late = max(_late_fraction(steady.sync_t, period), _late_fraction(walking.sync_t, period))
    ok = n / elapsed >= 0.99 * args.rate and late < 0.01 and load < 0.60 and sdo_after == 0
    print(f"  goal (rate, < 1 % late steady and cycling, no SDO, < 60 % load): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
