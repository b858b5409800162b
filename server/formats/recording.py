"""A recording on disk: the MCAP file format (its JSON-schema channels), what the recorder tells of one
(``RecordingInfo``), and finding, reading and exporting the files. Shared by the recorder (which writes them), the
console (which serves them), Foxglove live (the same schemas) and ``wpconsole retune`` (which reads them).

Channels: ``/state`` (the fields of ``GET /api/state``, one message per tick), ``/command``, ``/faults``,
``/events``, ``/timing`` (each tick's ``tick``, ``period_s``, ``compute_s``); see ``server.recorder.writer``.
"""

from __future__ import annotations

import csv
import json
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.reader import NonSeekingReader

from server.formats.state import StateOut


@dataclass(frozen=True)
class RecordingInfo:
    """One recording: id, name, running, samples written, drops (snapshots lost), start/stop [s, epoch]; state:
    ``running``, ``stopped`` or ``failed`` (a write failed, e.g. a full disk: the file ends there, readable), and
    reason: why it failed (None otherwise)."""

    id: str
    name: str
    running: bool
    samples: int
    drops: int
    started_s: float
    stopped_s: float | None
    state: Literal["running", "stopped", "failed"]
    reason: str | None


ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,100}$")


_OBJ: dict[str, Any] = {"type": "object"}


#: The fields of each ``/timing`` message (one per tick): its tick, ``Snapshot.period_s`` and ``compute_s`` [s].
TIMING_FIELDS = ("tick", "period_s", "compute_s")


SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/state": ("wpconsole.State", StateOut.model_json_schema()),
    "/command": ("wpconsole.Command", {**_OBJ, "properties": {"kind": {"type": "string"}, "t_s": {"type": "number"}}}),
    "/faults": ("wpconsole.Faults", {**_OBJ, "properties": {"t_s": {"type": "number"}, "faults": {"type": "array"}}}),
    "/events": ("wpconsole.Event", {**_OBJ, "properties": {"event": {"type": "string"}, "t_s": {"type": "number"}}}),
    "/timing": ("wpconsole.Timing", {**_OBJ, "properties": {k: {"type": "number"} for k in TIMING_FIELDS}}),
}


def mcap_file(directory: Path, rec_id: str) -> Path | None:
    """The finished (or still growing) MCAP file of ``rec_id`` in ``directory``, None when unknown."""
    if not ID_PATTERN.match(rec_id):
        return None
    path = directory / f"{rec_id}.mcap"
    return path if path.is_file() else None


def csv_file(directory: Path, rec_id: str, info: RecordingInfo | None) -> Path | None:
    """/state of a finished recording as CSV (exported once, cached beside the MCAP file); None when
    unknown or still running (``info``: what the recorder knows of it, None for a file of an earlier run)."""
    path = mcap_file(directory, rec_id)
    if path is None or (info is not None and info.running):
        return None
    out = path.with_suffix(".csv")
    if not out.exists() or out.stat().st_mtime < path.stat().st_mtime:
        export_csv(path, out)
    return out


def read_messages(path: Path, topic: str | None = None) -> Iterator[tuple[str, dict[str, Any]]]:
    """(topic, decoded JSON) of every complete chunk, in file order; works on files cut short too."""
    with open(path, "rb") as f:
        reader = NonSeekingReader(f)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                if topic is None or channel.topic == topic:
                    yield channel.topic, json.loads(message.data)
        except (EndOfFile, RecordLengthLimitExceeded, struct.error):  # a file cut short (in a record, or in a
            return  # chunk's message index): everything up to its last complete chunk


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list) and all(not isinstance(v, dict | list) for v in value):
        for i, v in enumerate(value):
            out[f"{prefix}_{i}"] = v
    else:
        out[prefix] = json.dumps(value) if isinstance(value, list) else value


def export_csv(mcap_path: Path, csv_path: Path) -> int:
    """Write the /state channel of ``mcap_path`` as CSV (nested fields flattened); returns the row count."""
    rows = 0
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w: csv.DictWriter[str] | None = None
        for _, msg in read_messages(mcap_path, "/state"):
            flat: dict[str, Any] = {}
            msg["faults"] = ";".join(x["code"] for x in msg["faults"])
            msg["notes"] = ";".join(msg["notes"])
            _flatten("", msg, flat)
            if w is None:
                w = csv.DictWriter(f, fieldnames=list(flat), extrasaction="ignore")
                w.writeheader()
            w.writerow(flat)
            rows += 1
    tmp.replace(csv_path)
    return rows
