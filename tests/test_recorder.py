"""The MCAP recorder off the control thread: no lost ticks, channels, CSV export, a cut file still reads."""

from __future__ import annotations

import csv
import json
import re
import threading
import time
from pathlib import Path

import pytest
from loop_support import ideal_loop
from mcap.reader import make_reader
from server_support import wait_for

from controller.commands import ArmCommand
from controller.types import ControlStatus
from server.control.loop import ControlLoop
from server.errors import Refused
from server.formats.recording import SCHEMAS, export_csv, read_messages
from server.recorder import writer as recorder
from server.recorder.recordings import Recordings
from server.recorder.writer import CHUNK_SIZE


def make(tmp_path: Path) -> tuple[ControlLoop, Recordings]:
    loop, _ = ideal_loop()
    return loop, Recordings(tmp_path, loop, lambda: ControlStatus(held=True, owner="rec-test"))


def test_every_tick_is_recorded_while_the_loop_runs_flat_out(tmp_path: Path) -> None:
    loop, recs = make(tmp_path)
    loop.run_ticks(10)
    rec = recs.start("flat")
    loop.submit(ArmCommand("enable"))
    loop.submit(ArmCommand("stop"))
    first = loop.run_ticks(1)
    loop.run_ticks(7_999)
    last = loop.latest()
    recs.log("/events", {"event": "marker"})
    info = recs.stop(rec.id)
    assert first is not None and last is not None
    assert info is not None and not info.running and info.drops == 0
    assert info.samples == last.tick - first.tick + 1 == 8_000
    path = tmp_path / f"{rec.id}.mcap"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    # Without the arm's frames: the console's own channels only, none of the Foxglove ones.
    assert sorted(c.topic for c in summary.channels.values()) == sorted(SCHEMAS)
    assert counts["/state"] == 8_000
    assert summary.statistics.chunk_count > 4  # chunked: a kill loses at most the last one
    faults = [m for _, m in read_messages(path, "/faults")]
    assert faults and faults[0]["faults"] == []  # the first sample's (empty) fault set is recorded
    states = [m for _, m in read_messages(path, "/state")]
    assert states[0]["stopped"] and states[0]["control"] == {"held": True, "owner": "rec-test"}
    events = [m for _, m in read_messages(path, "/events")]
    assert {k: v for k, v in events[0].items() if k != "t_s"} == {"event": "recording_started", "name": "flat"}
    assert events[-1] == {"event": "recording_stopped", "samples": 8_000, "drops": 0}
    assert "marker" in [m["event"] for m in events]
    schema = json.loads(next(s.data for s in summary.schemas.values() if s.name == "wpconsole.State"))
    assert schema["type"] == "object" and "q_rad" in schema["properties"]
    # Chunks of at most CHUNK_SIZE (a SIGKILL loses at most one), zstd-compressed; the writer named.
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert max(c.uncompressed_size for c in summary.chunk_indexes) <= CHUNK_SIZE + 16 * 1024
    with open(path, "rb") as f:
        header = make_reader(f).get_header()
    assert (header.profile, header.library) == ("", "wpconsole")
    # Every message numbered in the order written, across channels: 1, 2, 3, ... (a missing one shows).
    with open(path, "rb") as f:
        seqs = [m.sequence for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert seqs == list(range(1, len(seqs) + 1))


def test_a_recording_is_written_while_it_runs_and_logs_commands(tmp_path: Path) -> None:
    """The writer drains as the loop runs, not at the stop; ``/command`` and ``/events`` messages carry their
    time since the start; any other topic is refused; its thread is a daemon (a recording left running never
    keeps the process alive)."""
    loop, recs = make(tmp_path)
    rec = recs.start("live")
    t0 = time.monotonic()
    (thread,) = (t for t in threading.enumerate() if t.name == f"recorder-{rec.id}")
    assert thread.daemon and thread.is_alive()
    loop.run_ticks(500)
    assert wait_for(lambda: recs.get(rec.id).samples == 500, timeout_s=10.0)  # type: ignore[union-attr]
    recs.log("/command", {"command": "set_mode", "mode": "hold"})
    with pytest.raises(ValueError, match="topic must be /command or /events, got '/state'"):
        recs.log("/state", {"tick": 0})
    elapsed_s = time.monotonic() - t0
    recs.stop(rec.id)
    path = tmp_path / f"{rec.id}.mcap"
    ((_, command),) = list(read_messages(path, "/command"))
    assert set(command) == {"t_s", "command", "mode"} and 0.0 <= command["t_s"] <= elapsed_s + 0.1
    assert [m["tick"] for _, m in read_messages(path, "/state")] == list(range(1, 501))


def test_csv_export_of_the_state_channel(tmp_path: Path) -> None:
    loop, recs = make(tmp_path)
    rec = recs.start("csv")
    loop.run_ticks(300)
    assert recs.csv_path(rec.id) is None  # still running
    recs.stop(rec.id)
    out = recs.csv_path(rec.id)
    assert out is not None
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 300
    assert [int(r["tick"]) for r in rows] == list(range(1, 301))
    assert {"q_rad_0", "q_rad_4", "wrench_n_2", "ee_position_m_0", "gains.stiffness_n_per_m_2", "loop.rate_hz"} <= set(
        rows[0]
    )
    assert float(rows[0]["ee_position_m_0"]) == pytest.approx(0.4927, abs=1e-3)


def test_a_file_cut_short_reads_back_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    loop, recs = make(tmp_path)
    rec = recs.start("cut")
    loop.run_ticks(5000)
    recs.stop(rec.id)
    path = tmp_path / f"{rec.id}.mcap"
    data = path.read_bytes()
    assert len(data) > 4 * CHUNK_SIZE // 8
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    ticks = [m["tick"] for _, m in read_messages(cut, "/state")]
    assert 1000 < len(ticks) < 5000
    assert ticks == list(range(1, len(ticks) + 1))
    assert export_csv(cut, tmp_path / "cut.csv") == len(ticks)


def test_names_are_checked_and_running_recordings_are_capped(tmp_path: Path) -> None:
    _, recs = make(tmp_path)
    with pytest.raises(ValueError, match="name"):
        recs.start("../etc/passwd")
    started = [recs.start("a") for _ in range(4)]
    assert len({r.id for r in started}) == 4
    with pytest.raises(Refused, match="at most 4"):
        recs.start("b")
    recs.stop_all()
    assert all(not recs.get(r.id).running for r in started)  # type: ignore[union-attr]
    assert recs.mcap_path("../x") is None and recs.mcap_path("unknown") is None


def test_ids_are_the_start_time_and_name_and_never_reuse_a_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``<YYYYmmdd-HHMMSS>-<name>`` (name ``rec`` when none), then ``-2``, ``-3`` ... for the same second; a file
    left by an earlier server is never overwritten."""
    _, recs = make(tmp_path)
    assert re.fullmatch(r"\d{8}-\d{6}-rec", (first := recs.start()).id) and first.name == "rec"
    monkeypatch.setattr(recorder.time, "strftime", lambda fmt: "20261215-120000")
    (tmp_path / "20261215-120000-b.mcap").write_bytes(b"an earlier server's recording")
    got = [recs.start("a"), recs.start("a"), recs.start("b")]
    assert [(r.id, r.name) for r in got] == [
        ("20261215-120000-a", "a"),
        ("20261215-120000-a-2", "a"),
        ("20261215-120000-b-2", "b"),
    ]
    recs.stop_all()
    assert (tmp_path / "20261215-120000-b.mcap").read_bytes() == b"an earlier server's recording"
