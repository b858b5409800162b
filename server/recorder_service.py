"""The recorder outside the console: it reads every tick from shared memory and outlives a console crash.

``RecorderService`` runs in the supervisor's process (``wpconsole serve``), in its own thread: it drains
the state stream with a deep buffer (``bus.RECORDER_BUFFER`` ticks, seconds of stall), decodes each
sample into the same ``Snapshot`` the loop made and feeds the ordinary ``Recordings`` (MCAP writers,
each in its own thread). A jump in the tick numbers is a gap: every running recording gets a ``gap``
event naming the ticks lost; a new control process (another pid) gets a ``control_restarted`` event.
It answers the console's requests (start, stop, list, log, control status) on the ``recorder`` service.

``RecorderClient`` is the console's side: the same methods the app and hub use of ``Recordings``.
"""

from __future__ import annotations

import ctypes
import json
import logging
import threading
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import Any

from controller.types import ControlStatus
from server.errors import Refused
from server.foxglove_schemas import ArmFrames
from server.ipc import bus
from server.ipc.state import StateDecoder, StateSample
from server.link import RecordingInfo
from server.recorder import Recordings, csv_file, mcap_file
from server.subscriptions import Subscriptions

log = logging.getLogger("wpconsole.recorder")

DRAIN_PERIOD_S = 0.01
#: Hub events after which the lock is held (by the event's owner) or free; a new console starts free.
LOCK_TAKEN = ("lock_acquired", "lock_forced")
LOCK_FREE = ("lock_released", "lock_expired", "console_started")
REQUEST_TIMEOUT_S = 5.0
#: An answer slower than this is logged with its operation and time [s] (a starved or stuck recorder shows).
SLOW_ANSWER_S = 1.0
#: /command and /events messages the console sends the recorder in one request at most.
LOG_BATCH = 32


class _Feed(Subscriptions):
    """The recordings' snapshot source: subscriptions filled from the decoded state stream."""

    rt_priority: int | None = None
    rt_error: str | None = None


class RecorderService:
    """Recordings of instance ``instance`` in ``directory``, fed from shared memory by one thread."""

    def __init__(self, instance: str, directory: Path, backend: str, frames: ArmFrames | None = None) -> None:
        self.instance = instance
        self.backend = backend
        self._feed = _Feed()
        self._control = ControlStatus(held=False)
        self.recordings = Recordings(directory, self._feed, lambda: self._control, frames=frames)
        self.last_tick = 0
        self.last_pid: int | None = None
        self.gaps = 0
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder-service", daemon=True)

    def start(self, timeout_s: float = 10.0) -> None:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("the recorder service did not open its shared memory in time")

    def stop(self) -> None:
        """Drain what is still in shared memory, finalise every recording, end the thread."""
        self._stop.set()
        self._thread.join(10.0)
        self.recordings.stop_all()

    def _run(self) -> None:
        node = bus.open_node()
        state = bus.state_service(node, self.instance).subscriber_builder().buffer_size(bus.RECORDER_BUFFER).create()
        server = bus.recorder_service(node, self.instance).server_builder().create()
        decoder = StateDecoder(self.backend)
        self._ready.set()
        while True:
            stopping = self._stop.is_set()
            self._drain(state, decoder)
            while (request := server.receive()) is not None:
                request.send_copy(self._answer(request.payload().contents))
                request.delete()
            if stopping:
                return
            self._stop.wait(DRAIN_PERIOD_S)

    def _drain(self, sub: Any, decoder: StateDecoder) -> None:
        size = ctypes.sizeof(StateSample)
        while (s := sub.receive()) is not None:
            raw = StateSample.from_buffer_copy(ctypes.string_at(s.payload_ptr, size))
            s.delete()
            self._track(int(raw.tick), int(raw.pid))
            if self._feed:
                self._feed.put(decoder.decode(raw).snapshot)

    def _track(self, tick: int, pid: int) -> None:
        if self.last_pid is not None and pid != self.last_pid:
            self.recordings.log("/events", {"event": "control_restarted", "pid": pid, "previous_pid": self.last_pid})
        elif self.last_pid is not None and tick != self.last_tick + 1:
            self.gaps += 1
            lost = tick - self.last_tick - 1
            log.warning("state stream gap: %d ticks lost after tick %d", lost, self.last_tick)
            self.recordings.log(
                "/events", {"event": "gap", "after_tick": self.last_tick, "next_tick": tick, "lost": lost}
            )
        self.last_tick, self.last_pid = tick, pid

    def _answer(self, request: Any) -> bus.RecorderReply:
        try:
            args = json.loads(bytes(request.text[: request.len]))
            result = self._handle(args)
            return _reply(True, result)
        except (Refused, ValueError, KeyError, TypeError) as exc:
            return _reply(False, {"error": type(exc).__name__, "reason": str(exc)})

    def _handle(self, args: dict[str, Any]) -> Any:
        op = args["op"]
        recs = self.recordings
        if op == "start":
            return asdict(recs.start(args.get("name")))
        if op in ("stop", "get"):
            info = (recs.stop if op == "stop" else recs.get)(args["id"])
            return None if info is None else asdict(info)
        if op == "list":
            return [asdict(i) for i in recs.list()]
        if op == "log":
            message = args["message"]
            self._follow_lock(message)
            recs.log(args["topic"], message)
            return None
        if op == "logs":
            for topic, message in args["messages"]:
                self._follow_lock(message)
                recs.log(topic, message)
            return None
        raise ValueError(f"unknown recorder request {op!r}")

    def _follow_lock(self, message: dict[str, Any]) -> None:
        """Who holds the control lock, for each /state sample, as the hub's own events tell it."""
        event = message.get("event")
        if event in LOCK_TAKEN:
            self._control = ControlStatus(held=True, owner=message.get("owner"))
        elif event in LOCK_FREE:
            self._control = ControlStatus(held=False)


def _reply(ok: bool, result: Any) -> bus.RecorderReply:
    data = json.dumps(result).encode()
    if len(data) > bus.RECORDER_TEXT_BYTES:
        ok, data = False, json.dumps({"error": "ValueError", "reason": "reply too long"}).encode()
    r = bus.RecorderReply()
    r.ok, r.len = int(ok), len(data)
    r.text = data
    return r


class RecorderClient:
    """The recordings of the supervisor's recorder: ``server.link.RecordingStore`` over shared memory."""

    def __init__(self, instance: str, directory: Path) -> None:
        self.directory = Path(directory)
        self._lock = threading.Lock()
        node = bus.open_node()
        self._node = node
        self._client = bus.recorder_service(node, instance).client_builder().create()
        self._logs: deque[tuple[str, dict[str, Any]]] = deque()
        self._log_ready = threading.Event()
        self._logs_done = threading.Condition()
        self._logs_queued = self._logs_sent = 0
        threading.Thread(target=self._send_logs, name="recorder-log", daemon=True).start()

    def _call(self, **args: Any) -> Any:
        data = json.dumps(args).encode()
        if len(data) > bus.RECORDER_TEXT_BYTES:
            raise ValueError("request too long for the recorder")
        req = bus.RecorderRequest()
        req.len = len(data)
        req.text = data
        with self._lock:
            pending = self._client.send_copy(req)
            sent = time.monotonic()
            while (response := pending.receive()) is None:
                if time.monotonic() - sent > REQUEST_TIMEOUT_S:
                    pending.delete()
                    log.warning("the recorder did not answer %r in %.1f s", args["op"], REQUEST_TIMEOUT_S)
                    raise Refused("the recorder did not answer in time")
                time.sleep(0.002)
            if (waited_s := time.monotonic() - sent) > SLOW_ANSWER_S:
                log.warning("the recorder took %.1f s to answer %r", waited_s, args["op"])
            reply = response.payload().contents
            ok, result = bool(reply.ok), json.loads(bytes(reply.text[: reply.len]))
            response.delete()
            pending.delete()
        if not ok:
            raise (ValueError if result["error"] == "ValueError" else Refused)(result["reason"])
        return result

    def start(self, name: str | None = None) -> RecordingInfo:
        return RecordingInfo(**self._call(op="start", name=name))

    def stop(self, rec_id: str) -> RecordingInfo | None:
        """Stop ``rec_id`` after the messages logged so far reached the recorder (the audit of the last commands)."""
        with self._logs_done:
            queued = self._logs_queued
            self._logs_done.wait_for(lambda: self._logs_sent >= queued, REQUEST_TIMEOUT_S)
        result = self._call(op="stop", id=rec_id)
        return None if result is None else RecordingInfo(**result)

    def get(self, rec_id: str) -> RecordingInfo | None:
        result = self._call(op="get", id=rec_id)
        return None if result is None else RecordingInfo(**result)

    def list(self) -> list[RecordingInfo]:
        return [RecordingInfo(**i) for i in self._call(op="list")]

    def log(self, topic: str, message: dict[str, Any]) -> None:
        """Queue a /command or /events message for the running recordings (sent in order, never waited for)."""
        with self._logs_done:
            self._logs_queued += 1
            self._logs.append((topic, message))
        self._log_ready.set()

    def _send_logs(self) -> None:
        while True:
            self._log_ready.wait()
            self._log_ready.clear()
            while self._logs:
                batch = [self._logs.popleft() for _ in range(min(LOG_BATCH, len(self._logs)))]
                try:
                    self._call(op="logs", messages=batch)  # one round trip for what queued meanwhile
                except ValueError:  # too long together: one by one
                    for topic, message in batch:
                        self._send_one(topic, message)
                except Refused as exc:
                    log.warning("%d messages did not reach the recorder: %s", len(batch), exc)
                with self._logs_done:
                    self._logs_sent += len(batch)
                    self._logs_done.notify_all()

    def _send_one(self, topic: str, message: dict[str, Any]) -> None:
        try:
            self._call(op="log", topic=topic, message=message)
        except (Refused, ValueError) as exc:
            log.warning("a %s message did not reach the recorder: %s", topic, exc)

    def stop_all(self) -> None:
        """The console never finalises the supervisor's recordings (they outlive it); nothing to do."""

    def mcap_path(self, rec_id: str) -> Path | None:
        return mcap_file(self.directory, rec_id)

    def csv_path(self, rec_id: str) -> Path | None:
        return csv_file(self.directory, rec_id, self.get(rec_id))
