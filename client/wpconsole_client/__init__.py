"""Python client of the WorkPartner compliance console (``wpconsole serve``).

``Console`` (blocking) and ``AsyncConsole`` (asyncio) have the same methods: every REST call, typed
(``wpconsole_client.types``); ``control()`` takes the control lock and keeps its lease alive; ``stream()``
iterates states over the WebSocket across console restarts; ``wait_until()`` and ``settle()``;
``record()`` and ``download()``. ``read_recording(path)`` opens a recording as pandas tables (the ``data``
extra). Errors are ``wpconsole_client.errors`` exceptions with the console's words.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from wpconsole_client.aio import AsyncConsole
from wpconsole_client.console import Console
from wpconsole_client.errors import (
    ConsoleError,
    ConsoleUnreachable,
    Invalid,
    LeaseLost,
    NotFound,
    ProtocolMismatch,
    Refused,
    TooLarge,
    Unauthorized,
    WaitTimeout,
)
from wpconsole_client.stream import Gap
from wpconsole_client.types import Config, FixtureBox, FixturePlane, Health, RecordingInfo, State

if TYPE_CHECKING:
    from wpconsole_client.data import RecordingTables, read_recording

__all__ = [
    "AsyncConsole",
    "Config",
    "Console",
    "ConsoleError",
    "ConsoleUnreachable",
    "FixtureBox",
    "FixturePlane",
    "Gap",
    "Health",
    "Invalid",
    "LeaseLost",
    "NotFound",
    "ProtocolMismatch",
    "RecordingInfo",
    "RecordingTables",
    "Refused",
    "State",
    "TooLarge",
    "Unauthorized",
    "WaitTimeout",
    "read_recording",
]


def __getattr__(name: str) -> Any:
    """``read_recording`` and ``RecordingTables`` load pandas and mcap only when asked for."""
    if name in ("read_recording", "RecordingTables"):
        from wpconsole_client import data

        return getattr(data, name)
    raise AttributeError(f"module 'wpconsole_client' has no attribute {name!r}")
