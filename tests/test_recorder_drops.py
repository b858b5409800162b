"""A recording whose writer is slower than the loop drops ticks and says exactly how many: the snapshots
published while it ran = samples written + drops, in its info, its ``recording_stopped`` event, the sum of its
``samples_dropped`` events, and the gaps in the ticks of its ``/state`` channel."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from loop_support import ideal_loop

from controller.types import ControlStatus
from server.formats.recording import read_messages
from server.recorder.recordings import Recordings
from server.recorder.reserved_file import ReservedFile

#: A disk that takes this long per write [s]: a 256 KiB chunk holds ~200 ticks (0.2 s at 1 kHz).
SLOW_WRITE_S = 0.05


def test_a_writer_slower_than_the_loop_reports_its_drops_exactly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    loop, _ = ideal_loop()
    recs = Recordings(tmp_path, loop, lambda: ControlStatus(held=False, owner=None), queue_depth=300)
    write = ReservedFile.write

    def slow_write(self: ReservedFile, data: bytes) -> int:
        time.sleep(SLOW_WRITE_S)
        return write(self, data)

    monkeypatch.setattr(ReservedFile, "write", slow_write)
    loop.run_ticks(5)
    rec = recs.start("slow")
    t0 = time.monotonic()
    published = 0
    for _ in range(40):  # 4000 ticks, 100 every 10 ms of wall time: 10 kHz, ten times real time
        loop.run_ticks(100)
        published += 100
        time.sleep(0.01)
    info = recs.stop(rec.id)
    elapsed_s = time.monotonic() - t0
    assert info is not None
    assert info.drops > 0, "the writer kept up: the test did not load it"
    assert info.samples + info.drops == published == 4000
    print(f"published {published}, written {info.samples}, dropped {info.drops}")
    path = tmp_path / f"{rec.id}.mcap"
    ticks = [m["tick"] for _, m in read_messages(path, "/state")]
    assert len(ticks) == info.samples
    assert ticks == sorted(ticks) and ticks[0] == 6 and ticks[-1] <= 4005
    assert (4005 - 6 + 1) - len(ticks) == info.drops  # every missing tick is a counted drop
    events = [m for _, m in read_messages(path, "/events")]
    stopped = events[-1]
    assert stopped["event"] == "recording_stopped"
    assert (stopped["samples"], stopped["drops"]) == (info.samples, info.drops)
    dropped = [e for e in events if e["event"] == "samples_dropped"]
    assert dropped and sum(e["drops"] for e in dropped) == info.drops == dropped[-1]["total"]
    assert all(0.0 < e["t_s"] < elapsed_s for e in dropped)  # seconds since the recording started
    totals = [e["total"] for e in dropped]
    assert totals == sorted(totals)


def test_a_writer_that_keeps_up_drops_nothing_and_logs_no_drop(tmp_path: Path) -> None:
    loop, _ = ideal_loop()
    recs = Recordings(tmp_path, loop, lambda: ControlStatus(held=False, owner=None), queue_depth=5000)
    rec = recs.start("fast")
    loop.run_ticks(3000)
    info = recs.stop(rec.id)
    assert info is not None and (info.samples, info.drops) == (3000, 0)
    events = [m["event"] for _, m in read_messages(tmp_path / f"{rec.id}.mcap", "/events")]
    assert "samples_dropped" not in events and events[-1] == "recording_stopped"
