"""The parts of issue 24 that need no served console: the supervisor judges a promoted console only once it serves
(its first heartbeat's grace); a recording the disk refuses more room ends ``failed`` into its reserve while the
others go on and are told; the recording's clock maps a restarted arm time after the time before it; the event
loop's lag is the worst of the last 10 s. Clocks are fakes, numbers exact."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import pytest
from loop_support import ideal_loop
from mcap.reader import make_reader

from controller.types import ControlStatus
from server.console.lag import WINDOW_S, LoopLag
from server.recorder.clock import RecordingClock
from server.recorder.recordings import Recordings
from server.supervisor import HANG_AFTER_S, START_TIMEOUT_S, ConsoleWatch


def test_a_promoted_console_is_judged_only_once_it_serves() -> None:
    watch = ConsoleWatch(promoted_s=100.0)
    watch.last_beat_s = 100.1  # its link beat once while it built the page and the live servers
    assert not watch.hung(100.1 + HANG_AFTER_S + 0.5)  # not serving yet: its start-up is no hang
    assert watch.hung(100.0 + START_TIMEOUT_S + 0.1)  # ... unless it never comes up
    watch.serving_s = 103.0
    assert not watch.hung(103.0 + HANG_AFTER_S - 0.01)  # its first heartbeat's grace, from serving on
    assert watch.hung(103.0 + HANG_AFTER_S + 0.01)
    watch.last_beat_s = 104.0
    assert not watch.hung(104.0 + HANG_AFTER_S - 0.01) and watch.hung(104.0 + HANG_AFTER_S + 0.01)


def test_a_recording_refused_more_room_fails_readable_and_the_others_are_told(tmp_path: Path) -> None:
    loop, _ = ideal_loop()
    recs = Recordings(tmp_path, loop, lambda: ControlStatus(held=False, owner=None), queue_depth=5000)
    a, b = recs.start("a"), recs.start("b")
    loop.run_ticks(500)
    rec_a = recs._recs[a.id]

    def refused(nbytes: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path))

    rec_a._file._grow = refused  # type: ignore[method-assign]
    for _ in range(40):  # until its next growth (every 256 KiB): ~2 s of ticks
        loop.run_ticks(100)
        if (info := recs.get(a.id)) is not None and info.state == "failed":
            break
    loop.run_ticks(200)
    rec_a.stop()
    info_a, info_b = recs.get(a.id), recs.stop(b.id)
    assert info_a is not None and info_b is not None
    assert (info_a.state, info_a.running) == ("failed", False) and "No space left on device" in (info_a.reason or "")
    assert info_b.state == "stopped" and info_b.samples > info_a.samples
    msgs_a, msgs_b = _messages(tmp_path / f"{a.id}.mcap"), _messages(tmp_path / f"{b.id}.mcap")
    ticks = [m["tick"] for t, m in msgs_a if t == "/state"]
    assert ticks == list(range(1, info_a.samples + 1)) and len(ticks) == info_a.samples  # every tick up to the end
    told = [m for t, m in msgs_b if t == "/events" and m["event"] == "recording_failed"]
    assert len(told) == 1 and told[0]["id"] == a.id and "No space left" in told[0]["reason"], told
    assert len([m for t, m in msgs_b if t == "/state"]) == info_b.samples  # b went on


def _messages(path: Path) -> list[tuple[str, dict]]:  # type: ignore[type-arg]
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(c.topic, json.loads(m.data)) for _, c, m in reader.iter_messages(log_time_order=False)]


def test_the_recording_clock_maps_a_restarted_arm_time_after_the_time_before() -> None:
    mono = [0]
    clock = RecordingClock(lambda: mono[0])
    start = clock.start_ns
    assert clock.sample(5.0, 100) == (start, False)
    mono[0] = 10**9
    assert clock.sample(6.0, 1100) == (start + 10**9, False)  # the arm's own spacing
    mono[0] = 4 * 10**9  # 3 s without samples: a new control process, its time from 0
    t_ns, restarted = clock.sample(0.001, 1)
    assert restarted and t_ns == start + 4 * 10**9 and clock.restarts == 1  # where the clock is now, never back
    assert clock.sample(0.002, 2) == (t_ns + 10**6, False)
    assert clock.now_ns() == t_ns + 10**6  # events: never before the last sample


def test_the_loop_lag_is_the_worst_of_the_last_ten_seconds() -> None:
    now = [0.0]
    lag = LoopLag(lambda: now[0])
    assert lag.max_ms() == 0.0
    lag.note(1.0, 0.3)
    lag.note(2.0, 0.02)
    now[0] = 2.0
    assert lag.max_ms() == pytest.approx(300.0)
    now[0] = 1.0 + WINDOW_S + 0.01
    assert lag.max_ms() == pytest.approx(20.0)
