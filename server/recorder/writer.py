"""Recordings: every tick's snapshot into an MCAP file (the channels of ``server.formats.recording``), off the
control thread.

A ``Recording`` drains a loop ``Subscription`` (bounded, never blocks the loop) from its own thread: ``/state`` and
``/timing`` every tick, ``/faults`` when the fault set changes, ``/events`` (lock changes, start/stop, shutdown,
``stability_active`` / ``stability_relaxed``, ``collision`` / ``collision_cleared`` (``server.recorder.state_events``),
``samples_dropped`` whenever a writer slower than the loop let the
queue overflow; every command with its owner and outcome, ``server.console.audit``). Every channel's ``log_time``
comes from one clock (``server.recorder.clock``): across a control-process restart too, marked by an
``arm_time_restarted`` event. Every write goes to the kernel at once, and a chunk is closed when it is full or holds
``CHUNK_MAX_AGE_S`` of data, so a killed process loses at most that (``server.recorder.repair`` makes such a file
whole again). The file keeps room for its own end (``server.recorder.reserved_file``): when the disk is full, the
recording ends ``failed`` with the reason, its file closed readable by ``mcap.reader.make_reader``, and the other
recordings are told (``on_failed``). ``finish()`` writes the summary.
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
from typing import Any, Literal, Protocol

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from controller.types import ControlStatus, Snapshot
from server.formats.foxglove import FORCE_TOPIC, FRAMES_TOPIC, ROBOT_DESCRIPTION_TOPIC, ArmFrames, force_message
from server.formats.foxglove import SCHEMAS as FOXGLOVE_SCHEMAS
from server.formats.recording import SCHEMAS, RecordingInfo
from server.formats.state import json_safe, state_dict
from server.ipc.bus import STOP_TIMEOUT_S
from server.ipc.subscriptions import Subscription
from server.recorder.clock import RecordingClock
from server.recorder.reserved_file import ReservedFile
from server.recorder.state_events import StateEvents

CHUNK_SIZE = 256 * 1024
#: A chunk is closed (written) once its first message is this old [s]: with the thread's 20 ms batches and the
#: drain's 10 ms, a killed recorder loses at most 0.25 s.
CHUNK_MAX_AGE_S = 0.15
#: The room a recording keeps for its end [bytes]: the chunk being written and the one in memory, the summary's
#: fixed part; plus ``SUMMARY_BYTES_PER_CHUNK`` for each chunk written (its index in the summary).
RESERVE_BYTES = 2 * CHUNK_SIZE + 128 * 1024
SUMMARY_BYTES_PER_CHUNK = 256
#: Snapshots a recording may have queued before the loop drops (and counts) new ones: 2 min at 1 kHz.
QUEUE_DEPTH = 120_000
#: Recordings that may run at once (each one encodes every tick: more would load the control thread's core).
MAX_RUNNING = 4

#: With an arm's frames, a recording also writes Foxglove's ``/tf`` and ``/hand_force`` at most this often [s]
#: (of loop time) and ``/robot_description`` once: the schemas of Foxglove live (``server.formats.foxglove``).
FRAMES_PERIOD_S = 0.02

State = Literal["running", "stopped", "failed"]


class SnapshotSource(Protocol):
    """Where recordings take every tick's snapshot from: the in-process loop, or the recorder's feed of the
    control process's state stream (``server.recorder.service``)."""

    rt_priority: int | None
    rt_error: str | None

    def subscribe(self, maxlen: int) -> Subscription: ...

    def unsubscribe(self, sub: Subscription) -> None: ...


class _Full(Exception):
    """The disk refused the recording more room: it ends now, into its reserve."""


class Recording:
    """One MCAP file fed by a loop subscription. ``control``: the lock status for each /state sample;
    ``metadata``: MCAP metadata records written first (``server.formats.provenance``: what made it);
    ``on_failed(recording, reason)``: called from its thread when a write failure ends it.

    OSError (naming the directory) when the file or its reserve cannot be made: nothing is left on the disk."""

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
        on_failed: Callable[[Recording, str], None] | None = None,
    ) -> None:
        self.id, self.name, self.path = rec_id, name, path
        self._frames = None if frames is None else frames.for_thread()
        self._frames_t_s = -float("inf")
        self.control = control
        self.samples = 0
        self.started_s = time.time()
        self.stopped_s: float | None = None
        self.state: State = "running"
        #: Why it failed (None unless ``state`` is ``failed``).
        self.reason: str | None = None
        self.last_tick: int | None = None
        self._on_failed = on_failed
        self._loop = loop
        self._side: deque[tuple[str, dict[str, Any]]] = deque()
        self._clock = RecordingClock()
        self._file = ReservedFile(path, RESERVE_BYTES)
        try:
            self._writer = self._open_writer(metadata, frames is not None)
        except OSError:
            self._file.close()
            path.unlink(missing_ok=True)
            raise
        self._chunks, self._ending, self._seq, self._drops_logged = 0, False, 0, 0
        self._events = StateEvents()
        self._chunk_since: float | None = None  # monotonic time of the oldest message not yet in a written chunk
        self._last_fault_codes: tuple[str, ...] | None = None  # the first sample always writes /faults
        self._stop = threading.Event()
        self._sub: Subscription = loop.subscribe(maxlen=queue_depth)
        self._thread = threading.Thread(target=self._run, name=f"recorder-{rec_id}", daemon=True)
        self.log("/events", {"event": "recording_started", "name": name})
        self._thread.start()

    def _open_writer(self, metadata: Mapping[str, Mapping[str, str]] | None, foxglove: bool) -> Writer:
        writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)  # type: ignore[arg-type]
        writer.start(profile="", library="wpconsole")
        for record, data in (metadata or {}).items():  # what made it (server.formats.provenance), before any chunk
            writer.add_metadata(record, dict(data))
        self._channels: dict[str, int] = {}
        for topic, (schema_name, schema) in (SCHEMAS | (FOXGLOVE_SCHEMAS if foxglove else {})).items():
            sid = writer.register_schema(schema_name, SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            self._channels[topic] = writer.register_channel(topic, MessageEncoding.JSON, sid)
        return writer

    @property
    def running(self) -> bool:
        return self.state == "running"

    @property
    def drops(self) -> int:
        return self._sub.drops

    def info(self) -> RecordingInfo:
        times = (self.started_s, self.stopped_s)
        return RecordingInfo(
            self.id, self.name, self.running, self.samples, self.drops, *times, self.state, self.reason
        )

    def log(self, topic: str, message: dict[str, Any]) -> None:
        """Queue a /command or /events message (any thread); written by the recorder thread."""
        if topic not in ("/command", "/events"):
            raise ValueError(f"topic must be /command or /events, got {topic!r}")
        self._side.append((topic, {"t_s": time.time() - self.started_s, **message}))

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop after writing every snapshot published so far; writes the summary and closes the file."""
        self._stop.set()
        self._thread.join(timeout_s)

    # --- recorder thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        self._match_loop_priority()
        try:
            while not self._stop.is_set():
                self._write_batch()
                self._close_old_chunk()
                self._stop.wait(0.02)
            self._loop.unsubscribe(self._sub)
            self._write_batch()
        except _Full:
            self._fail(f"the disk is full: {self._file.full}")
        except Exception as exc:  # a write failed (no reserve on this filesystem, an I/O error): end it, readable
            self._fail(f"writing failed: {exc}")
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

    def _write_side(self) -> None:
        side = self._side
        while side:
            topic, msg = side.popleft()
            self._add(topic, msg, self._clock.now_ns())
        self._check_room()

    def _write_batch(self) -> None:
        self._write_side()
        batch = self._sub.drain()
        drops = self._sub.drops
        if drops != self._drops_logged:
            event = {"event": "samples_dropped", "drops": drops - self._drops_logged, "total": drops}
            self._add("/events", {"t_s": time.time() - self.started_s, **event}, self._clock.now_ns())
            self._drops_logged = drops
        if not batch:
            return
        control = self.control()
        for i, snap in enumerate(batch):
            self._write_snapshot(snap, control)
            self._check_room()  # a tick is written whole or not at all
            if i % 4 == 3:
                time.sleep(0)  # hand the GIL over: the control thread never waits for a whole batch

    def _close_old_chunk(self) -> None:
        if self._chunk_since is not None and time.monotonic() - self._chunk_since >= CHUNK_MAX_AGE_S:
            self._writer.flush()
            self._chunk_written()
            self._check_room()

    def _write_snapshot(self, snap: Snapshot, control: ControlStatus) -> None:
        t_ns, restarted = self._clock.sample(snap.t_s, snap.tick)
        if restarted:  # a new control process: its time and ticks start again, the recording's clock goes on
            mark = {"event": "arm_time_restarted", "tick": snap.tick, "loop_t_s": snap.t_s}
            self._add("/events", {**mark, "previous_tick": self.last_tick, "log_time_ns": t_ns}, t_ns)
        if self.samples == 0 and self._frames is not None:
            self._add(ROBOT_DESCRIPTION_TOPIC, {"data": self._frames.urdf}, t_ns)
        self._add("/state", state_dict(snap, control), t_ns)
        self._add("/timing", {"tick": snap.tick, "period_s": snap.period_s, "compute_s": snap.compute_s}, t_ns)
        if self._frames is not None and (restarted or snap.t_s - self._frames_t_s >= FRAMES_PERIOD_S - 1e-6):
            self._frames_t_s = snap.t_s
            if (tf := self._frames.message(snap.arm.q_rad, t_ns)) is not None:
                self._add(FRAMES_TOPIC, tf, t_ns)
            self._add(FORCE_TOPIC, force_message(snap.step.force_n), t_ns)
        self.samples += 1
        self.last_tick = snap.tick
        codes = tuple(f.code for f in snap.faults)
        if codes != self._last_fault_codes:
            self._last_fault_codes = codes
            faults = [{"code": f.code, "message": f.message, "t_s": f.t_s, "source": f.source} for f in snap.faults]
            self._add("/faults", {"t_s": snap.t_s, "tick": snap.tick, "faults": faults}, t_ns)
        for event in self._events.of(snap):  # the guard's and the contact detector's, from the state
            self._add("/events", event, t_ns)

    def _add(self, topic: str, msg: dict[str, Any], t_ns: int) -> None:
        """Write one message (``_check_room`` after a whole tick says whether the disk refused the file more room)."""
        self._seq += 1
        try:
            data = json.dumps(msg, allow_nan=False).encode()
        except ValueError:  # a non-finite number: written as text, the recording is never lost for it
            data = json.dumps(json_safe(msg)).encode()
        at = self._file.tell()
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq)
        if self._file.tell() != at:  # the message closed a full chunk
            self._chunk_written()
        elif self._chunk_since is None:
            self._chunk_since = time.monotonic()

    def _check_room(self) -> None:
        """``_Full`` when the disk refused the file more room (while running: its end goes into the reserve)."""
        if self._file.full is not None and self.state == "running" and not self._ending:
            raise _Full

    def _chunk_written(self) -> None:
        self._chunks += 1
        self._chunk_since = None
        self._file.reserve_bytes = RESERVE_BYTES + SUMMARY_BYTES_PER_CHUNK * self._chunks

    def _fail(self, reason: str) -> None:
        """End the recording ``failed``: no more samples, the reason in its /events and to the others."""
        self.state, self.reason = "failed", reason
        self._loop.unsubscribe(self._sub)
        event = {"event": "recording_failed", "id": self.id, "reason": reason, "samples": self.samples}
        self.log("/events", {**event, "last_tick": self.last_tick})
        if self._on_failed is not None:
            self._on_failed(self, reason)

    def _finish(self) -> None:
        """The events still queued, ``recording_stopped``, the summary; the file truncated to its data and closed."""
        self._ending = True
        try:
            self._write_side()
            event = {"event": "recording_stopped", "samples": self.samples, "drops": self.drops}
            self._add("/events", event, self._clock.now_ns())
            self._writer.finish()
        except Exception as exc:  # beyond the reserve (or none on this filesystem): the repair can mend the file
            if self.state != "failed":
                self.state, self.reason = "failed", f"writing failed: {exc}"
            self.reason = f"{self.reason}; the file could not be closed ({exc}): wpconsole recordings repair"
        finally:
            with contextlib.suppress(OSError):
                self._file.close()
            self.stopped_s = time.time()
            if self.state == "running":
                self.state = "stopped"
