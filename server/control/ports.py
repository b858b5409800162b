"""What the control loop needs of the objects it drives: the controller (``controller.Controller``) and the
per-tick exchange with another process (``server.control.io.ControlIO``)."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Protocol

from controller.collision_values import CollisionSetting
from controller.commands import Command, FixturesConfig, ReplayCommand
from controller.types import ControlRequest, Gains, ModeCommand, Snapshot, Step
from hardware.base import ArmState


class ControllerLike(Protocol):
    """What the loop needs of ``controller.Controller``."""

    def step(self, state: ArmState, request: ControlRequest | None, dt_s: float) -> Step: ...

    def reset(self) -> None: ...

    @property
    def mode(self) -> ModeCommand: ...

    @property
    def gains(self) -> Gains: ...

    @property
    def force_limit_n(self) -> float: ...

    def set_payload(self, mass_kg: float) -> None: ...

    def rebias(self, reanchor: bool = True) -> None: ...

    def payload_problem(self) -> str | None: ...

    def replay_command(self, command: ReplayCommand) -> str | None: ...
    def set_fixtures(self, config: FixturesConfig) -> str | None: ...

    def set_stability(self, enabled: bool) -> None: ...

    def set_collision(self, setting: CollisionSetting) -> None: ...

    @property
    def collision(self) -> CollisionSetting:
        """Whole-arm contact detection's setting in force."""
        ...


class LoopInbox(Protocol):
    """What a tick's I/O may do to its loop (``server.control.tick.LoopTick``): queue a command, latch a fault."""

    def submit(self, command: Command) -> Future[None]: ...

    def add_fault(self, code: str, message: str, t_s: float = 0.0) -> None: ...


class TickIO(Protocol):
    """What a loop exchanges with another process once per tick (``server.control.io``): ``poll`` runs at
    the start of a tick (take commands, watch the console; never blocks), ``publish`` after it (the
    tick's snapshot out, the commands taken in ``poll`` answered)."""

    def poll(self, loop: LoopInbox) -> None: ...

    def publish(self, snap: Snapshot) -> None: ...
