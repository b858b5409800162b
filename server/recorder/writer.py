"""Recordings: every tick's snapshot into an MCAP file (the channels of ``server.formats.recording``), off the
control thread.

A ``Recording`` drains a loop ``Subscription`` (bounded, never blocks the loop) from its own thread: ``/state`` and
``/timing`` every tick, ``/faults`` when the fault set changes, ``/events`` (lock changes, start/stop, shutdown,
``stability_active`` / ``stability_relaxed``, ``samples_dropped`` whenever a writer slower than the loop let the
queue overflow; every command with its owner and outcome, ``server.console.audit``). The file is opened
unbuffered, so every finished chunk is in the kernel: a killed process loses at most the chunk being filled
(read such a file with ``read_messages``). ``finish()`` writes the summary.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from controller.types import ControlStatus, Snapshot
from server.formats.foxglove import FORCE_TOPIC, FRAMES_TOPIC, ROBOT_DESCRIPTION_TOPIC, ArmFrames, force_message
from server.formats.foxglove import SCHEMAS as FOXGLOVE_SCHEMAS
from server.formats.recording import SCHEMAS, RecordingInfo
from server.formats.state import json_safe, state_dict
from server.ipc.bus import STOP_TIMEOUT_S
from server.ipc.subscriptions import Subscription

CHUNK_SIZE = 256 * 1024
#: Snapshots a recording may have queued before the loop drops (and counts) new ones: 2 min at 1 kHz.
QUEUE_DEPTH = 120_000
#: Recordings that may run at once (each one encodes every tick: more would load the control thread's core).
MAX_RUNNING = 4

#: With an arm's frames, a recording also writes Foxglove's ``/tf`` and ``/hand_force`` at most this often [s]
#: (of loop time) and ``/robot_description`` once: the schemas of Foxglove live (``server.formats.foxglove``).
FRAMES_PERIOD_S = 0.02


class SnapshotSource(Protocol):
    """Where recordings take every tick's snapshot from: the in-process loop, or the recorder's feed of the
    control process's state stream (``server.recorder.service``)."""

    rt_priority: int | None
    rt_error: str | None

    def subscribe(self, maxlen: int) -> Subscription: ...

    def unsubscribe(self, sub: Subscription) -> None: ...


class _FlushingFile:
    """A binary file that hands every write to the kernel at once: the writer writes whole chunks,
    so a killed process loses at most the chunk being filled. (An unbuffered ``open(..., buffering=0)``
    corrupts files: the mcap writer does not retry short raw writes.)"""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb")  # noqa: SIM115 - closed by close()

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._f.flush()
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class Recording:
    """One MCAP file fed by a loop subscription. ``control``: the lock status for each /state sample;
    ``metadata``: MCAP metadata records written first (``server.formats.provenance``: what made it)."""

    def __init__(
        self,
        rec_id: str,
        name: str,
        path: Path,
        loop: SnapshotSource,
        control: Callable[[], ControlStatus],
        queue_depth: int = QUEUE_DEPTH,
        frames: ArmFrames | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        self.id, self.name, self.path = rec_id, name, path
        self._frames = None if frames is None else frames.for_thread()
        self._frames_t_s = -float("inf")
        self.control = control
        self.samples = 0
        self.started_s = time.time()
        self.stopped_s: float | None = None
        self._loop = loop
        self._side: deque[tuple[str, dict[str, Any]]] = deque()
        self._file = _FlushingFile(path)
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)  # type: ignore[arg-type]
        self._writer.start(profile="", library="wpconsole")
        for record, data in (metadata or {}).items():  # what made it (server.formats.provenance), before any chunk
            self._writer.add_metadata(record, dict(data))
        self._channels: dict[str, int] = {}
        for topic, (schema_name, schema) in SCHEMAS.items():
            sid = self._writer.register_schema(schema_name, SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
        for topic, (schema_name, schema) in FOXGLOVE_SCHEMAS.items() if frames is not None else ():
            sid = self._writer.register_schema(schema_name, SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
        self._t0_ns = time.time_ns()
        self._t0_arm: float | None = None
        self._last_fault_codes: tuple[str, ...] | None = None  # the first sample always writes /faults
        self._stability_active = False
        self._seq = 0
        self._drops_logged = 0
        self._stop = threading.Event()
        self._sub: Subscription = loop.subscribe(maxlen=queue_depth)
        self._thread = threading.Thread(target=self._run, name=f"recorder-{rec_id}", daemon=True)
        self.log("/events", {"event": "recording_started", "name": name})
        self._thread.start()

    @property
    def running(self) -> bool:
        return self.stopped_s is None

    @property
    def drops(self) -> int:
        return self._sub.drops

    def info(self) -> RecordingInfo:
        return RecordingInfo(self.id, self.name, self.running, self.samples, self.drops, self.started_s, self.stopped_s)

    def log(self, topic: str, message: dict[str, Any]) -> None:
        """Queue a /command or /events message (any thread); written by the recorder thread."""
        if topic not in ("/command", "/events"):
            raise ValueError(f"topic must be /command or /events, got {topic!r}")
        self._side.append((topic, {"t_s": time.time() - self.started_s, **message}))

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop after writing every snapshot published so far; writes the summary and closes the file."""
        if self._stop.is_set():
            self._thread.join(timeout_s)
            return
        self._stop.set()
        self._thread.join(timeout_s)

    # --- recorder thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        self._match_loop_priority()
        try:
            while not self._stop.is_set():
                self._write_batch()
                self._stop.wait(0.02)
            self._loop.unsubscribe(self._sub)
            self._write_batch()
        finally:
            self._finish()

    def _match_loop_priority(self) -> None:
        """Under a real-time control thread, run just below it: a recorder preempted by other processes
        while it holds the GIL would stall the control thread for a whole OS time slice."""
        prio = self._loop.rt_priority
        if prio is None or self._loop.rt_error is not None:
            return
        with contextlib.suppress(AttributeError, OSError, ValueError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, prio - 1)))

    def _write_batch(self) -> None:
        side = self._side
        while side:
            topic, msg = side.popleft()
            self._add(topic, msg, time.time_ns())
        batch = self._sub.drain()
        drops = self._sub.drops
        if drops != self._drops_logged:
            event = {"event": "samples_dropped", "drops": drops - self._drops_logged, "total": drops}
            self._add("/events", {"t_s": time.time() - self.started_s, **event}, time.time_ns())
            self._drops_logged = drops
        if not batch:
            return
        control = self.control()
        for i, snap in enumerate(batch):
            self._write_snapshot(snap, control)
            if i % 4 == 3:
                time.sleep(0)  # hand the GIL over: the control thread never waits for a whole batch

    def _write_snapshot(self, snap: Snapshot, control: ControlStatus) -> None:
        if self._t0_arm is None:
            self._t0_arm = snap.t_s
            if self._frames is not None:
                self._add(ROBOT_DESCRIPTION_TOPIC, {"data": self._frames.urdf}, self._t0_ns)
        t_ns = self._t0_ns + int(max(0.0, snap.t_s - self._t0_arm) * 1e9)
        self._add("/state", state_dict(snap, control), t_ns)
        self._add("/timing", {"tick": snap.tick, "period_s": snap.period_s, "compute_s": snap.compute_s}, t_ns)
        if self._frames is not None and snap.t_s - self._frames_t_s >= FRAMES_PERIOD_S - 1e-6:
            self._frames_t_s = snap.t_s
            if (tf := self._frames.message(snap.arm.q_rad, t_ns)) is not None:
                self._add(FRAMES_TOPIC, tf, t_ns)
            self._add(FORCE_TOPIC, force_message(snap.step.force_n), t_ns)
        self.samples += 1
        codes = tuple(f.code for f in snap.faults)
        if codes != self._last_fault_codes:
            self._last_fault_codes = codes
            faults = [{"code": f.code, "message": f.message, "t_s": f.t_s, "source": f.source} for f in snap.faults]
            self._add("/faults", {"t_s": snap.t_s, "tick": snap.tick, "faults": faults}, t_ns)
        stab = snap.step.stability
        if stab.active != self._stability_active:  # the guard's events travel in the state, like the faults
            self._stability_active = stab.active
            event = "stability_active" if stab.active else "stability_relaxed"
            msg = {"event": event, "t_s": snap.t_s, "tick": snap.tick, "damping_scale": stab.damping_scale}
            self._add("/events", msg, t_ns)

    def _add(self, topic: str, msg: dict[str, Any], t_ns: int) -> None:
        self._seq += 1
        try:
            data = json.dumps(msg, allow_nan=False).encode()
        except ValueError:  # a non-finite number: written as text, the recording is never lost for it
            data = json.dumps(json_safe(msg)).encode()
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq)

    def _finish(self) -> None:
        try:
            event = {"event": "recording_stopped", "samples": self.samples, "drops": self.drops}
            self._add("/events", event, time.time_ns())
        finally:
            self._writer.finish()
            self._file.close()
            self.stopped_s = time.time()
