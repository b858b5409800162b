"""The control process: the arm backend, the controller, the loop and its shared-memory I/O."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ControlProcessStatus:
    """What the console knows of the process that runs the loop: its pid, whether it ticks, its last tick."""

    pid: int | None
    alive: bool
    ticks: int
