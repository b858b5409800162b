"""Benchmark: five emulated Elmo drives (can-sim, WorkPartner) at 250 Hz on python-can's virtual bus.

A wall-clock-paced loop (read -> small sine set-point -> command) runs for ``--seconds``; an observer
bus on the same channel counts every frame. Prints the achieved cycle rate, late cycles (SYNC sent more
than half a period after its slot), SYNC interval jitter, frames per second by kind, and the bus load
those frames would put on a 1 Mbit/s bus from worst-case frame lengths (stuff bits included).
Goal: 250 Hz, < 1 % late, < 60 % load.

    .venv/bin/python bench/bench_can.py [--seconds 30] [--rate 250] [--bitrate 1000000]
"""

from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hardware.description import workpartner_description
from hardware.elmo import open_can_sim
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


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0)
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
        q0 = arm.read().q_rad.copy()
        amp = np.array([0.05, 0.05, 0.05, 0.05, 0.1])
        n = round(args.seconds * args.rate)
        sync_t = np.empty(n)
        late = 0
        f0, b0, k0 = counter.snapshot()
        t_start = time.perf_counter()
        slot = t_start
        for i in range(n):
            now = time.perf_counter()
            if slot > now:
                time.sleep(slot - now)
            s = arm.read()
            q = q0 + amp * np.sin(2 * np.pi * 0.2 * s.t_s)
            arm.command(q)
            sent = time.perf_counter()
            sync_t[i] = sent
            if sent - slot > 0.5 * period:
                late += 1
            slot += period
            if sent - slot > period:  # fell a whole slot behind: do not burst to catch up
                slot = sent
        elapsed = time.perf_counter() - t_start
        time.sleep(0.05)
        f1, b1, k1 = counter.snapshot()
        final = arm.read()
    finally:
        arm.close()
        notifier.stop()
        observer.shutdown()
    dt = np.diff(sync_t) * 1e3
    frames = f1 - f0
    kinds = k1 - k0
    load = (b1 - b0) / elapsed / args.bitrate
    print(f"can-sim, 5 emulated drives, {args.rate:g} Hz target, {args.seconds:g} s, virtual bus")
    print(f"  cycles                 {n}  in {elapsed:.2f} s -> {n / elapsed:.1f} Hz achieved")
    print(f"  late cycles (> T/2)    {late}  ({100.0 * late / n:.2f} %)")
    print(
        f"  SYNC interval [ms]     median {np.median(dt):.3f}  p99 {np.percentile(dt, 99):.3f}  max {dt.max():.3f}"
        f"  (target {1e3 * period:.3f})"
    )
    print(f"  frames                 {frames}  -> {frames / elapsed:.0f} frames/s")
    for k, v in sorted(kinds.items()):
        print(f"    {k:<10} {v / elapsed:8.1f} /s")
    print(f"  bus load @ {args.bitrate / 1e6:g} Mbit/s  {100.0 * load:.1f} % (worst-case frame bits)")
    print(f"  faults at the end      {[f.code for f in final.faults] or 'none'}; enabled {final.enabled}")
    ok = n / elapsed >= 0.99 * args.rate and late / n < 0.01 and load < 0.60
    print(f"  goal (rate, < 1 % late, < 60 % load): {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
