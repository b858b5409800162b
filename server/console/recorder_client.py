"""The console's side of the supervisor's recorder (``server.recorder.service``): the same methods the app and
hub use of ``Recordings`` (``server.console.seams.RecordingStore``), each a request over shared memory."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

from server.errors import InsufficientStorage, PortError, Refused
from server.formats.recording import RecordingInfo, csv_file, mcap_file
from server.ipc import bus
from server.ipc.bus import STOP_TIMEOUT_S

log = logging.getLogger("wpconsole.recorder")

#: How long the console waits for an answer [s]; a stop waits for its recording's writer too.
REQUEST_TIMEOUT_S = 5.0
#: An answer slower than this is logged with its operation and time [s] (a starved or stuck recorder shows).
SLOW_ANSWER_S = 1.0
#: /command and /events messages the console sends the recorder in one request at most.
LOG_BATCH = 32


def _refusal(kind: str, reason: str) -> Exception:
    """The recorder's refusal as the console raises it: ValueError (422), a full disk 507, the rest 409."""
    if kind == "ValueError":
        return ValueError(reason)
    error: type[PortError] = InsufficientStorage if kind == InsufficientStorage.__name__ else Refused
    return error(reason)


class RecorderClient:
    """The recordings of the supervisor's recorder: ``server.console.seams.RecordingStore`` over shared memory."""

    def __init__(self, instance: str, directory: Path) -> None:
        self.directory = Path(directory)
        self._lock = threading.Lock()  # around each call into the iceoryx2 client, never across a wait
        self._slots = threading.BoundedSemaphore(bus.RECORDER_ACTIVE_REQUESTS)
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
        timeout_s = REQUEST_TIMEOUT_S + (STOP_TIMEOUT_S if args["op"] == "stop" else 0.0)
        with self._slots:  # each request waits for its own answer: a slow stop holds up no other request
            with self._lock:
                pending = self._client.send_copy(req)
            sent = time.monotonic()
            while (response := self._receive(pending)) is None:
                if time.monotonic() - sent > timeout_s:
                    with self._lock:
                        pending.delete()
                    log.warning("the recorder did not answer %r in %.1f s", args["op"], timeout_s)
                    raise Refused("the recorder did not answer in time")
                time.sleep(0.002)
            if (waited_s := time.monotonic() - sent) > SLOW_ANSWER_S:
                log.warning("the recorder took %.1f s to answer %r", waited_s, args["op"])
            with self._lock:
                reply = response.payload().contents
                ok, result = bool(reply.ok), json.loads(bytes(reply.text[: reply.len]))
                response.delete()
                pending.delete()
        if not ok:
            raise _refusal(result["error"], result["reason"])
        return result

    def _receive(self, pending: Any) -> Any:
        with self._lock:
            return pending.receive()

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
