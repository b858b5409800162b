"""The loop's inbox: commands from other threads, taken once per tick at its start and never waited for.

A lock-free deque (``append``/``popleft`` are atomic in CPython). ``take()`` merges the queued controller requests
(``ControlRequest.merged``) and applies everything else in order: arm actions through the loop (``arm_action``:
enable, disable, stop and reset change the loop's latches), payload, re-bias, replay, fixtures, stability and
contact detection settings to the controller, simulated-world values to the world (refused without one). Each
command's future is answered by the loop after the tick that applied it: None, or ``CommandRefused`` with the
reason.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from typing import TYPE_CHECKING

from controller.collision_values import CollisionSetting
from controller.commands import (
    ArmCommand,
    Command,
    CommandRefused,
    FixturesConfig,
    PayloadConfig,
    ReplayCommand,
    SensorRebias,
    StabilitySetting,
)
from controller.types import ControlRequest
from hardware.backends import WorldTarget

if TYPE_CHECKING:
    from server.control.ports import ControllerLike

#: A taken command's future and the loop's answer (None: applied).
Applied = list[tuple[Future[None], Exception | None]]


class Inbox:
    """Commands for one loop (module doc); ``put`` from any thread, ``take`` and ``fail_pending`` from the loop's."""

    def __init__(
        self,
        controller: ControllerLike,
        world: WorldTarget | None,
        backend: str,
        arm_action: Callable[[ArmCommand], Exception | None],
    ) -> None:
        self._queue: deque[tuple[Command, Future[None]]] = deque()
        self._controller = controller
        self._world = world
        self._backend = backend
        self._arm_action = arm_action

    def put(self, command: Command) -> Future[None]:
        """Queue ``command``; its future resolves after the tick that applied it."""
        fut: Future[None] = Future()
        self._queue.append((command, fut))
        return fut

    def take(self) -> tuple[ControlRequest | None, Applied]:
        """Merge queued requests (``ControlRequest.merged``), apply arm actions and world values in order."""
        request: ControlRequest | None = None
        applied: Applied = []
        queue = self._queue
        while queue:
            cmd, fut = queue.popleft()
            if not fut.set_running_or_notify_cancel():
                continue
            if isinstance(cmd, ControlRequest):
                request = cmd if request is None else request.merged(cmd)
                applied.append((fut, None))
            elif isinstance(cmd, ArmCommand):
                applied.append((fut, self._arm_action(cmd)))
            else:
                applied.append((fut, self._apply(cmd)))
        return request, applied

    def _apply(self, cmd: Command) -> Exception | None:
        """A setting for the controller, or a value for the simulated world."""
        ctl = self._controller
        why: str | None = None
        if isinstance(cmd, PayloadConfig):
            ctl.set_payload(cmd.mass_kg)
        elif isinstance(cmd, SensorRebias):
            ctl.rebias(cmd.reanchor)
        elif isinstance(cmd, ReplayCommand):
            why = ctl.replay_command(cmd)
        elif isinstance(cmd, FixturesConfig):
            why = ctl.set_fixtures(cmd)
        elif isinstance(cmd, StabilitySetting):
            ctl.set_stability(cmd.enabled)
        elif isinstance(cmd, CollisionSetting):
            ctl.set_collision(cmd)
        elif self._world is None:
            why = f"no simulated world on the {self._backend!r} backend"
        else:
            try:
                self._world.set_world(cmd)  # type: ignore[arg-type]
            except ValueError as exc:  # a value this world cannot take (a drive fault without emulated drives)
                why = str(exc)
        return None if why is None else CommandRefused(why)

    def fail_pending(self, exc: Exception) -> None:
        """Answer every queued command with ``exc`` (the loop stopped)."""
        while self._queue:
            _, fut = self._queue.popleft()
            if fut.set_running_or_notify_cancel():
                fut.set_exception(exc)
