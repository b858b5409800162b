"""Where a downloaded recording goes: ``<directory>/<id>.mcap``, written as ``.part`` and renamed when whole."""

from __future__ import annotations

import re
from pathlib import Path

#: The recording ids the console makes (``<YYYYmmdd-HHMMSS>-<name>``).
RECORDING_ID = re.compile(r"^[A-Za-z0-9_-]{1,100}$")


def target_path(directory: str | Path, recording_id: str) -> Path:
    """``directory/<id>.mcap`` (the directory is created); ValueError for an id the console never makes."""
    if not RECORDING_ID.match(recording_id):
        raise ValueError(f"recording_id must match {RECORDING_ID.pattern}, got {recording_id!r}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return d / f"{recording_id}.mcap"


def part_path(target: Path) -> Path:
    return target.with_name(target.name + ".part")
