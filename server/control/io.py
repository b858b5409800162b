"""The control process's side of the shared memory, run inside the tick (``LoopTick.io``).

``poll`` (tick start): the console's heartbeat (none for ``console_timeout_s`` after one was seen:
latch ``console_lost``, which stops the arm), then every waiting command: decoded and validated, and
handed to the loop's inbox (which applies it in this same tick), or refused at once when it is malformed.
``publish`` (tick end): one ``StateSample`` out (a copy into shared memory, never blocking: safe
overflow), then the answer to each command taken in this tick. Nothing here waits, logs or allocates
beyond the few small values of a command.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from hardware.world import SimWorld
from server.control.ports import LoopInbox
from server.ipc import bus
from server.ipc.bus import Reply
from server.ipc.commands import decode_command
from server.ipc.state import StatePacker

#: The console is lost after this long without a heartbeat [s].
CONSOLE_TIMEOUT_S = 0.5


def _send_sample(loan: Callable[[], Any], address: int, size: int) -> None:
    """``Publisher.send_copy`` of the ``size`` bytes at ``address`` without its per-call Python checks (the payload
    type's origin twice, its size and alignment: fixed for the publisher's life, checked once in ``ControlIO``):
    loan a sample, copy the bytes in, mark it initialised, send. ``loan`` is the publisher's ``__loan_uninit``
    (iceoryx2's own ``loan_uninit`` minus its ``get_origin`` assert); ``__assume_init`` is what iceoryx2's
    ``send_copy`` calls (a module function: no class-private name mangling)."""
    sample = loan()
    ctypes.memmove(sample.payload_ptr, address, size)
    sample.__assume_init().send()


def _reply(ok: bool, reason: str = "") -> Reply:
    r = Reply()
    r.ok = 1 if ok else 0
    r.reason = reason.encode("utf-8", "replace")[: bus.REASON_BYTES - 1]
    return r


class ControlIO:
    """State out, commands and heartbeats in, for one loop; ``world_state``: the simulated world to publish
    beside each tick (``ControlLoop.world_state``)."""

    def __init__(
        self,
        node: Any,
        instance: str,
        pid: int,
        *,
        world_state: Callable[[], SimWorld | None],
        clock: Callable[[], float],
        console_timeout_s: float = CONSOLE_TIMEOUT_S,
    ) -> None:
        self._pub = bus.state_service(node, instance).publisher_builder().create()
        self._server = bus.command_service(node, instance).server_builder().create()
        self._beats = bus.heartbeat_service(node, instance).subscriber_builder().buffer_size(4).create()
        self._packer = StatePacker(pid)
        sample = self._packer.sample  # a StateSample, the state service's payload type (bus.state_service)
        self._sample_at = (getattr(self._pub, "__loan_uninit"), ctypes.addressof(sample), ctypes.sizeof(sample))
        self._clock = clock
        self._world_state = world_state
        self.console_timeout_s = console_timeout_s
        self.last_beat_s: float | None = None
        self.console_pid: int | None = None
        self._console_lost = False
        self._answers: list[tuple[Any, Future[None] | None, Reply | None]] = []

    # --- tick start -------------------------------------------------------------------------------
    def poll(self, loop: LoopInbox) -> None:
        self._watch_console(loop)
        while (request := self._server.receive()) is not None:
            self._answers.append(self._take(loop, request))

    def _watch_console(self, loop: LoopInbox) -> None:
        """A console that went silent, or another console than the one that beat before (the first one died
        and a new one came up faster than the timeout): either way the operator who held it is gone."""
        now = self._clock()
        while (beat := self._beats.receive()) is not None:
            pid = int(beat.payload().contents.pid)
            beat.delete()
            if self.console_pid is not None and pid != self.console_pid:
                loop.add_fault(
                    "console_lost",
                    f"the console (pid {self.console_pid}) was replaced by pid {pid}: the arm holds; reset to go on",
                )
            self.console_pid = pid
            self.last_beat_s = now
            self._console_lost = False
        if self.last_beat_s is None or self._console_lost:
            return
        silent = now - self.last_beat_s
        if silent > self.console_timeout_s:
            self._console_lost = True
            loop.add_fault(
                "console_lost",
                f"no heartbeat from the console (pid {self.console_pid}) for {silent:.2f} s: the arm holds; "
                "reset when the console is back",
            )

    def _take(self, loop: LoopInbox, request: Any) -> tuple[Any, Future[None] | None, Reply | None]:
        try:
            command = decode_command(request.payload().contents)
        except ValueError as exc:
            return request, None, _reply(False, f"bad command: {exc}")
        return request, loop.submit(command), None

    # --- tick end ---------------------------------------------------------------------------------
    def publish(self, snap: Any) -> None:
        self._packer.pack(snap, self._world_state())
        _send_sample(*self._sample_at)
        if not self._answers:
            return
        keep: list[tuple[Any, Future[None] | None, Reply | None]] = []
        for request, fut, reply in self._answers:
            if reply is None and fut is not None:
                if not fut.done():
                    keep.append((request, fut, None))
                    continue
                exc = fut.exception()
                reply = _reply(exc is None, "" if exc is None else str(exc))
            request.send_copy(reply)
            request.delete()
        self._answers = keep
