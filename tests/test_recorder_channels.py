"""What a recording's channels hold, message by message: log times in the loop's clock, one /timing per
/state, and (with the arm's frames) one /robot_description at the start, /tf and /hand_force at 50 Hz of loop
time; /faults and the stability guard's /events once per change. Written for the mutants of
``Recording._write_snapshot`` that the channel-level tests let through."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from loop_support import ideal_loop
from mcap.reader import make_reader

from controller.commands import ArmCommand
from controller.types import ControlStatus, StabilityState
from hardware.base import Fault
from server.formats.foxglove import SCHEMAS as FOXGLOVE_SCHEMAS
from server.formats.foxglove import ArmFrames
from server.ipc.subscriptions import Subscriptions
from server.recorder.recordings import Recordings
from server.recorder.writer import FRAMES_PERIOD_S

TICKS = 1500  # 1.5 s of loop time: a log time scaled 1e-9 too much is off by a whole nanosecond after 1 s


def _messages(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(log time [ns], decoded JSON)], in file order."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out


def test_log_times_timing_and_the_foxglove_channels_of_a_recording(tmp_path: Path) -> None:
    loop, ctrl = ideal_loop()
    frames = ArmFrames(ctrl.arm)
    recs = Recordings(tmp_path, loop, lambda: ControlStatus(held=True, owner="t"), frames=frames)
    loop.run_ticks(10)  # the recording starts mid-run: its clock starts at its own first tick
    rec = recs.start("channels")
    loop.submit(ArmCommand("enable"))
    loop.run_ticks(TICKS)
    recs.stop(rec.id)
    path = tmp_path / f"{rec.id}.mcap"
    got = _messages(path)
    with open(path, "rb") as f:  # the Foxglove channels carry the live server's schemas, byte for byte
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id] for c in summary.channels}
    for topic, (schema_name, schema) in FOXGLOVE_SCHEMAS.items():
        assert (schemas[topic].name, schemas[topic].data) == (schema_name, json.dumps(schema).encode()), topic

    states = got["/state"]
    assert len(states) == TICKS
    t0_ns, first = states[0]
    for log_ns, s in states:  # the loop's clock, from the recording's first tick, to the nanosecond
        assert log_ns == t0_ns + int(max(0.0, s["t_s"] - first["t_s"]) * 1e9), (s["tick"], log_ns - t0_ns)
    assert states[-1][0] - t0_ns == int((states[-1][1]["t_s"] - first["t_s"]) * 1e9) > 1_400_000_000

    timing = got["/timing"]  # one per /state, at its log time, with the loop's own period and compute time
    assert [(t, m["tick"]) for t, m in timing] == [(t, s["tick"]) for t, s in states]
    assert all(set(m) == {"tick", "period_s", "compute_s"} for _, m in timing)
    assert all(m["period_s"] > 0.0 and m["compute_s"] > 0.0 for _, m in timing[1:])

    (desc_ns, desc), *more = got["/robot_description"]  # once, at the start, the arm's URDF
    assert not more and desc_ns == t0_ns and desc == {"data": frames.urdf}

    tfs, forces = got["/tf"], got["/hand_force"]
    span_s = states[-1][1]["t_s"] - first["t_s"]
    assert len(tfs) == len(forces) == int(span_s / FRAMES_PERIOD_S + 1e-6) + 1  # 50 Hz of loop time
    by_time = {t: s for t, s in states}
    for (tf_ns, tf), (f_ns, f) in zip(tfs, forces, strict=True):
        s = by_time[tf_ns]
        assert f_ns == tf_ns and [f["x"], f["y"], f["z"]] == s["wrench_n"]
        assert len(tf["transforms"]) == len(frames.links)


class _Feed(Subscriptions):
    """A snapshot source of hand-made snapshots (no real-time priority)."""

    rt_priority = None
    rt_error = None


def test_faults_and_the_stability_guards_events_are_recorded_when_they_change(tmp_path: Path) -> None:
    loop, _ = ideal_loop()
    base = loop.run_ticks(1)
    assert base is not None
    feed = _Feed()
    recs = Recordings(tmp_path, feed, lambda: ControlStatus(held=False))
    rec = recs.start("changes")
    fault = Fault("force_limit", "force 180.0 N over the limit 150 N", 0.0301, "controller")
    for k in range(100):  # a fault from tick 30 to 59; the guard active from tick 40 to 69
        stab = StabilityState(active=40 <= k < 70, damping_scale=2.5 if 40 <= k < 70 else 1.0)
        step = dataclasses.replace(base.step, stability=stab)
        faults = (fault,) if 30 <= k < 60 else ()
        feed.put(dataclasses.replace(base, tick=1000 + k, t_s=1.0 + k * 0.001, step=step, faults=faults))
    recs.stop(rec.id)
    got = _messages(tmp_path / f"{rec.id}.mcap")
    assert len(got["/state"]) == 100
    f_one = {"code": "force_limit", "message": fault.message, "t_s": 0.0301, "source": "controller"}
    assert [m for _, m in got["/faults"]] == [  # the first sample's set, then each change: exactly three
        {"t_s": 1.0, "tick": 1000, "faults": []},
        {"t_s": 1.0 + 30 * 0.001, "tick": 1030, "faults": [f_one]},
        {"t_s": 1.0 + 60 * 0.001, "tick": 1060, "faults": []},
    ]
    guard = [m for _, m in got["/events"] if m["event"].startswith("stability")]
    assert guard == [
        {"event": "stability_active", "t_s": 1.0 + 40 * 0.001, "tick": 1040, "damping_scale": 2.5},
        {"event": "stability_relaxed", "t_s": 1.0 + 70 * 0.001, "tick": 1070, "damping_scale": 1.0},
    ]


def test_a_non_finite_reading_never_loses_the_recording(tmp_path: Path) -> None:
    """A faulted arm's NaN pose is recorded as null, without a /tf frame (there is no pose to draw); a
    message with a NaN in it is written with the number as text: the recording goes on after both."""
    loop, ctrl = ideal_loop()
    base = loop.run_ticks(1)
    assert base is not None
    feed = _Feed()
    recs = Recordings(tmp_path, feed, lambda: ControlStatus(held=False), frames=ArmFrames(ctrl.arm))
    rec = recs.start("nan")
    nan_q = dataclasses.replace(base.arm, q_rad=np.full(5, np.nan))
    for k in range(100):  # a frame every 20 ms: ticks 0, 20, 40, 60, 80; the pose is NaN from 20 to 39
        feed.put(dataclasses.replace(base, tick=k, t_s=k * 0.001, arm=nan_q if 20 <= k < 40 else base.arm))
    recs.log("/events", {"event": "note", "value": float("nan")})
    for k in range(100, 200):
        feed.put(dataclasses.replace(base, tick=k, t_s=k * 0.001))
    recs.stop(rec.id)
    got = _messages(tmp_path / f"{rec.id}.mcap")
    states = [m for _, m in got["/state"]]
    assert [s["tick"] for s in states] == list(range(200))
    assert states[20]["q_rad"] == [None] * 5 and states[40]["q_rad"] == pytest.approx(list(base.arm.q_rad))
    tf_ns = [t for t, _ in got["/tf"]]
    state_ns = {s["tick"]: t for (t, _), s in zip(got["/state"], states, strict=True)}
    assert tf_ns == [state_ns[k] for k in range(0, 200, 20) if k != 20]
    assert len(got["/hand_force"]) == 10  # the force has a value (0 for NaN) at every frame time
    events = [m for _, m in got["/events"]]
    assert {"event": "note", "value": "nan"}.items() <= next(e for e in events if e["event"] == "note").items()
    assert events[-1] == {"event": "recording_stopped", "samples": 200, "drops": 0}
