"""What the /timing channel costs the recorder, and how fast retune replays a recording.

Recorder: one Recording's per-tick write, CPU time of the writing thread (``_write_snapshot``: /state,
/timing, /faults when they change) on a real snapshot, against the same write without /timing, measured in the
same run (ratio). Retune: ticks
replayed per second of CPU against the recording's own real time (a 1 kHz recording replays this many times
faster than it was made).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from controller.types import ControlStatus
from hardware.world import ExternalForce
from server.recorder.recordings import Recordings
from server.recorder.writer import Recording
from server.tools.experiments.rig import Rig
from server.tools.retune.replay import load_recording, replay

N = 2000


def per_tick_write_us(rec: Recording, snap: object, timing: bool) -> float:
    writer = rec._writer
    add = writer.add_message
    if not timing:
        skip = rec._channels["/timing"]
        writer.add_message = lambda ch, *a, **k: None if ch == skip else add(ch, *a, **k)  # type: ignore[method-assign]
    control = ControlStatus(held=False)
    t0 = time.thread_time()
    for _ in range(N):
        rec._write_snapshot(snap, control)  # type: ignore[arg-type]
    dt = time.thread_time() - t0
    writer.add_message = add  # type: ignore[method-assign]
    return dt / N * 1e6


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp, Rig("workpartner", "sim", progress=False) as rig:
        recs = Recordings(Path(tmp), rig.loop, lambda: ControlStatus(held=False))
        info = recs.start("bench")
        rig.enable()
        rig.mode("follow")
        rig.set_world(ExternalForce((10.0, 0.0, 0.0), start_s=rig.sim_time_s, duration_s=1.0))
        rig.run(2.0)
        recs.stop(info.id)
        path = Path(tmp) / f"{info.id}.mcap"
        snap = rig.last
        side = Recording("side", "side", Path(tmp) / "side.mcap", rig.loop, lambda: ControlStatus(held=False))
        base, with_timing = [], []
        for _ in range(6):  # alternating rounds in the same run (the loop is not ticking: its thread idles)
            base.append(per_tick_write_us(side, snap, timing=False))
            with_timing.append(per_tick_write_us(side, snap, timing=True))
        side.stop()
        b, w = min(base), min(with_timing)
        print(f"recorder write per tick (best of 6): {b:.1f} us without /timing, {w:.1f} us with (ratio {w / b:.2f})")
        rec = load_recording(path)
        t0 = time.process_time()
        replay(rec)
        cpu = time.process_time() - t0
        real = len(rec.t_s) * rec.dt_s
        print(f"retune replay: {len(rec.t_s)} ticks in {cpu * 1e3:.0f} ms CPU, {real / cpu:.1f}x faster than real time")


if __name__ == "__main__":
    main()
