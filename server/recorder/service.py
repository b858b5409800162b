"""The recorder outside the console: it reads every tick from shared memory and outlives a console crash.

``RecorderService`` runs in the supervisor's process (``wpconsole serve``), in its own thread: it drains
the state stream with a deep buffer (``bus.RECORDER_BUFFER`` ticks, seconds of stall), decodes each
sample into the same ``Snapshot`` the loop made and feeds the ordinary ``Recordings`` (MCAP writers,
each in its own thread). A jump in the tick numbers is a gap: every running recording gets a ``gap``
event naming the ticks lost; a new control process (another pid) gets a ``control_restarted`` event.
It answers the console's requests (start, stop, list, log, control status) on the ``recorder`` service,
between batches of ``DRAIN_BATCH`` samples however far behind it is, and a stop in a thread of its own
(``server.console.recorder_client.RecorderClient`` is the console's side). No request ends it: a refusal is
answered with its kind (``InsufficientStorage`` for a start the disk cannot hold, 507 on the console), anything
unexpected too, and it goes on serving. At its start it repairs, in a thread of its own, the recordings a killed
recorder left unfinished in its directory (``server.recorder.repair``).
"""

from __future__ import annotations

import ctypes
import json
import logging
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import asdict
from pathlib import Path
from typing import Any

from controller.types import ControlStatus
from server.errors import PortError
from server.formats.foxglove import ArmFrames
from server.ipc import bus
from server.ipc.state import StateSample
from server.ipc.state_decode import StateDecoder
from server.ipc.subscriptions import Subscriptions
from server.recorder.recordings import Recordings
from server.recorder.repair import repair_unfinished

log = logging.getLogger("wpconsole.recorder")

DRAIN_PERIOD_S = 0.01
#: Samples drained at most between two looks at the console's requests: a recorder behind by seconds of ticks
#: (starved, or stopped and continued) answers within one batch, not after the whole backlog.
DRAIN_BATCH = 100
#: Hub events after which the lock is held (by the event's owner) or free; a new console starts free.
LOCK_TAKEN = ("lock_acquired", "lock_forced")
LOCK_FREE = ("lock_released", "lock_expired", "console_started")


class _Feed(Subscriptions):
    """The recordings' snapshot source: subscriptions filled from the decoded state stream."""

    rt_priority: int | None = None
    rt_error: str | None = None


class RecorderService:
    """Recordings of instance ``instance`` in ``directory``, fed from shared memory by one thread; ``metadata``:
    the MCAP metadata records each starts with (``server.formats.provenance``)."""

    def __init__(
        self,
        instance: str,
        directory: Path,
        backend: str,
        frames: ArmFrames | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        self.instance = instance
        self.backend = backend
        self._feed = _Feed()
        self._control = ControlStatus(held=False)
        self.recordings = Recordings(directory, self._feed, lambda: self._control, frames=frames, metadata=metadata)
        self.last_tick = 0
        self.last_pid: int | None = None
        self.gaps = 0
        #: The unfinished recordings repaired at start (``server.recorder.repair.Repaired``).
        self.repaired: list[Any] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder-service", daemon=True)
        #: Feeds the recordings from shared memory (at most N samples, None: all); set by the thread.
        self._drain: Callable[[int | None], bool] = lambda at_most: False

    def start(self, timeout_s: float = 10.0) -> None:
        threading.Thread(target=self._repair, name="recorder-repair", daemon=True).start()
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("the recorder service did not open its shared memory in time")

    def _repair(self) -> None:
        """Mend what a killed recorder left in the directory (files a live recorder holds are skipped)."""
        try:
            self.repaired = repair_unfinished(self.recordings.directory)
        except Exception:
            log.exception("the repair of unfinished recordings failed")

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
        self._drain = lambda at_most: self._feed_from(state, decoder, at_most)
        self._ready.set()
        stops: list[tuple[Any, Future[bus.RecorderReply]]] = []  # requests answered when their stop is done
        while True:
            stopping = self._stop.is_set()
            behind = self._drain(None if stopping else DRAIN_BATCH)
            while (request := server.receive()) is not None:
                args = _args(request.payload().contents)
                if args is not None and args.get("op") == "stop":
                    stops.append((request, self._stop_in_a_thread(args)))
                else:
                    _send(request, self._answer(args))
            stops = _answer_done(stops)
            if stopping:
                return
            if not behind:
                self._stop.wait(DRAIN_PERIOD_S)

    def _stop_in_a_thread(self, args: dict[str, Any]) -> Future[bus.RecorderReply]:
        """Stop a recording in a thread of its own: it writes its backlog and closes (seconds when its writer
        fell behind) while this thread keeps draining and answering the other requests."""
        self._drain(None)  # the recording ends with the ticks published before the request, backlog or not
        answer: Future[bus.RecorderReply] = Future()
        threading.Thread(target=lambda: answer.set_result(self._answer(args)), name="recorder-stop").start()
        return answer

    def _feed_from(self, sub: Any, decoder: StateDecoder, at_most: int | None) -> bool:
        """Feed the samples waiting, ``at_most`` of them (None: all); True when it stopped with more waiting."""
        size = ctypes.sizeof(StateSample)
        n = 0
        while at_most is None or n < at_most:
            if (s := sub.receive()) is None:
                return False
            raw = StateSample.from_buffer_copy(ctypes.string_at(s.payload_ptr, size))
            s.delete()
            self._track(int(raw.tick), int(raw.pid))
            if self._feed:
                self._feed.put(decoder.decode(raw).snapshot)
            n += 1
        return True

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

    def _answer(self, args: dict[str, Any] | None) -> bus.RecorderReply:
        """The answer to one request; never raises (the recorder goes on serving whatever a request met)."""
        try:
            if args is None:
                raise ValueError("a recorder request is a JSON object")
            return _reply(True, self._handle(args))
        except (PortError, ValueError, KeyError, TypeError) as exc:
            return _reply(False, {"error": type(exc).__name__, "reason": str(exc.args[0]) if exc.args else ""})
        except Exception as exc:
            log.exception("the recorder failed a %r request", (args or {}).get("op"))
            return _reply(False, {"error": "Refused", "reason": f"the recorder failed: {type(exc).__name__}: {exc}"})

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


def _args(request: Any) -> dict[str, Any] | None:
    """A request's JSON object, None when it is not one."""
    try:
        args = json.loads(bytes(request.text[: request.len]))
    except ValueError:
        return None
    return args if isinstance(args, dict) else None


def _send(request: Any, reply: bus.RecorderReply) -> None:
    request.send_copy(reply)
    request.delete()


def _answer_done(stops: list[tuple[Any, Future[bus.RecorderReply]]]) -> list[tuple[Any, Future[bus.RecorderReply]]]:
    """Answer the stop requests whose stop is done; the ones still running."""
    running = []
    for request, answer in stops:
        if answer.done():
            _send(request, answer.result())
        else:
            running.append((request, answer))
    return running


def _reply(ok: bool, result: Any) -> bus.RecorderReply:
    data = json.dumps(result).encode()
    if len(data) > bus.RECORDER_TEXT_BYTES:
        ok, data = False, json.dumps({"error": "ValueError", "reason": "reply too long"}).encode()
    r = bus.RecorderReply()
    r.ok, r.len = int(ok), len(data)
    r.text = data
    return r
