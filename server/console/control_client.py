"""The console's link to the control process: the newest snapshot, commands with their answers, heartbeats.

One pump thread does all the shared-memory work of the console: every ``PUMP_PERIOD_S`` it keeps the
newest state sample (a viewer's buffer of 2: latest wins), sends the queued commands, resolves the
futures of the answered ones and publishes the heartbeat — but only while the console's event loop
shows it is alive (``beat()``), so a hung web server stops the heartbeat and the control process stops
the arm. ``latest()`` decodes the newest sample once per tick, however many viewers ask.

The control process is *lost* when no new tick arrived for ``CONTROL_TIMEOUT_S``: ``latest()`` then adds
the fault ``control_lost`` (source ``server``) and shows the arm disabled, pending commands are refused,
and ``status()`` says ``alive: False``.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import replace
from typing import Any

from controller.commands import Command, CommandRefused
from controller.types import Snapshot
from hardware.backends import SIMULATED_BACKENDS
from hardware.base import Fault
from hardware.world import SimWorld
from server.console.seams import ControlProcessStatus
from server.ipc import bus
from server.ipc.commands import encode_command
from server.ipc.state import StateSample
from server.ipc.state_decode import Decoded, StateDecoder

PUMP_PERIOD_S = 0.002
#: No new tick for this long: the control process is lost [s].
CONTROL_TIMEOUT_S = 0.3
HEARTBEAT_PERIOD_S = 0.1
#: The console's event loop must have beaten within this long for the pump to send a heartbeat [s].
BEAT_FRESH_S = 0.3


class IpcLink:
    """The control process of ``instance`` as the hub sees it: ``server.console.seams.ControlLink`` over shared memory.

    backend, rate_hz, force_limit_n: what the control process was started with (the same settings)."""

    def __init__(self, instance: str, *, backend: str, rate_hz: float, force_limit_n: float) -> None:
        self.instance = instance
        self.backend = backend
        self.rate_hz = rate_hz
        self.force_limit_n = force_limit_n
        self.simulated = backend in SIMULATED_BACKENDS
        self._decoder = StateDecoder(backend)
        self._raw: StateSample | None = None
        self._raw_at = 0.0
        self._decoded: Decoded | None = None
        self._outbox: deque[tuple[Command, Future[None]]] = deque()
        self._pending: list[tuple[Any, Future[None]]] = []
        self._beat_at = time.monotonic()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._pump, name="ipc-pump", daemon=True)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0) -> None:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("the shared-memory link did not open in time")
        if self._error is not None:
            raise RuntimeError(f"the shared-memory link failed: {self._error}")

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(2.0)
        self._fail_all("the console is shutting down")

    def beat(self) -> None:
        """Called from the console's event loop: it is alive (the pump heartbeats only then)."""
        self._beat_at = time.monotonic()

    # --- what the hub uses -------------------------------------------------------------------------
    def latest(self) -> Snapshot | None:
        d = self._current()
        if d is None:
            return None
        if self.alive:
            return d.snapshot
        return _lost(d.snapshot)

    def world_state(self) -> SimWorld | None:
        d = self._current()
        return None if d is None else d.world

    def submit(self, command: Command) -> Future[None]:
        """Queue ``command`` for the control process; the future resolves with its answer (``CommandRefused``)."""
        fut: Future[None] = Future()
        encode_command(command)  # TypeError / ValueError here, in the caller, not in the pump
        if not self.alive:
            fut.set_exception(CommandRefused("the control process is not running"))
            return fut
        self._outbox.append((command, fut))
        self._wake.set()
        return fut

    def wait_tick(self, after: int, timeout_s: float) -> Snapshot | None:
        deadline = time.monotonic() + timeout_s
        while True:
            snap = self.latest()
            if (snap is not None and snap.tick > after) or time.monotonic() >= deadline:
                return snap
            time.sleep(PUMP_PERIOD_S)

    @property
    def alive(self) -> bool:
        return self._raw is not None and time.monotonic() - self._raw_at <= CONTROL_TIMEOUT_S

    def status(self) -> ControlProcessStatus:
        d = self._current()
        return ControlProcessStatus(
            pid=None if d is None else d.pid, alive=self.alive, ticks=0 if d is None else d.snapshot.tick
        )

    def _current(self) -> Decoded | None:
        raw, d = self._raw, self._decoded
        if raw is None:
            return None
        if d is None or d.snapshot.tick != raw.tick or d.pid != raw.pid:
            d = self._decoder.decode(raw)
            self._decoded = d
        return d

    # --- pump thread -------------------------------------------------------------------------------
    def _pump(self) -> None:
        try:
            node = bus.open_node()
            state = bus.state_service(node, self.instance).subscriber_builder().buffer_size(2).create()
            client = bus.command_service(node, self.instance).client_builder().create()
            beats = bus.heartbeat_service(node, self.instance).publisher_builder().create()
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        heartbeat = bus.Heartbeat(pid=os.getpid(), seq=0)
        next_beat = 0.0
        while not self._stop.is_set():
            self._wake.wait(PUMP_PERIOD_S / 2 if self._pending else PUMP_PERIOD_S)
            self._wake.clear()
            now = time.monotonic()
            self._take_state(state, now)
            if not self.alive:
                self._fail_all("the control process is not running")
            self._send(client)
            self._collect()
            if now >= next_beat and now - self._beat_at <= BEAT_FRESH_S:
                heartbeat.seq += 1
                beats.send_copy(heartbeat)
                next_beat = now + HEARTBEAT_PERIOD_S

    def _take_state(self, sub: Any, now: float) -> None:
        newest = None
        while (s := sub.receive()) is not None:
            newest = StateSample.from_buffer_copy(ctypes.string_at(s.payload_ptr, ctypes.sizeof(StateSample)))
            s.delete()
        if newest is not None:
            self._raw, self._raw_at = newest, now

    def _send(self, client: Any) -> None:
        while self._outbox:
            command, fut = self._outbox.popleft()
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                self._pending.append((client.send_copy(encode_command(command)), fut))
            except Exception as exc:  # the service refused the request (too many in flight)
                fut.set_exception(CommandRefused(f"the command could not be sent to the control process: {exc}"))

    def _collect(self) -> None:
        keep = []
        for pending, fut in self._pending:
            response = pending.receive()
            if response is None:
                keep.append((pending, fut))
                continue
            reply = response.payload().contents
            ok, reason = bool(reply.ok), reply.reason.decode("utf-8", "replace")
            response.delete()
            pending.delete()
            if ok:
                fut.set_result(None)
            else:
                fut.set_exception(CommandRefused(reason))
        self._pending = keep

    def _fail_all(self, reason: str) -> None:
        for pending, fut in self._pending:
            pending.delete()
            if not fut.done():
                fut.set_exception(CommandRefused(reason))
        self._pending = []
        while self._outbox:
            _, fut = self._outbox.popleft()
            if fut.set_running_or_notify_cancel():
                fut.set_exception(CommandRefused(reason))


def _lost(snap: Snapshot) -> Snapshot:
    """``snap`` as the console shows it when the control process is gone: disabled, ``control_lost``."""
    fault = Fault("control_lost", f"the control process stopped answering after tick {snap.tick}", snap.t_s, "server")
    return replace(snap, enabled=False, stopped=True, faults=(*snap.faults, fault))
