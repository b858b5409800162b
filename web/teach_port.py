"""What the page's teach panel needs from the server (``web.teach_panel``); the server's
``server.console.teach_service.TeachService`` implements it with the same checks as REST (token, lease, validation).

Refusals raise ``web.port.RequestRefused`` (``str(exc)`` is the reason), like the console port's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class PathInfo:
    """One taught path: id (8 hex digits), name, duration [s], samples, created [s, epoch]."""

    id: str
    name: str
    duration_s: float
    samples: int
    created_s: float


class TeachPort(Protocol):
    """Teach and replay as the page uses them. Token: the operator token; lease: from ``acquire``."""

    @property
    def teaching(self) -> str | None:
        """The id of the path being taught, or None."""
        ...

    def paths(self) -> list[PathInfo]:
        """Every taught path, oldest first."""
        ...

    def positions(self, path_id: str) -> np.ndarray | None:
        """The hand positions (N, 3) [m] of a taught path, None when unknown."""
        ...

    def start_teach(self, token: str | None, lease: str | None, name: str) -> str:
        """Start teaching ``name`` (lease checked); its id."""
        ...

    def stop_teach(self, token: str | None, lease: str | None) -> PathInfo:
        """Stop teaching and save (lease checked)."""
        ...

    def replay(self, token: str | None, lease: str | None, path_id: str, speed: float) -> None:
        """Check the path and start replaying it at ``speed`` (lease checked); returns once the loop took it."""
        ...

    def stop_replay(self, token: str | None, lease: str | None) -> None:
        """End the running replay (lease checked): the arm holds."""
        ...
