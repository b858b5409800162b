"""A recording as tables: ``read_recording(path)`` gives one pandas DataFrame per channel of the MCAP file.

    from wpconsole_client import read_recording

    rec = read_recording("20260101-120000-sweep.mcap")
    rec.state[["ee_z_m", "force_z_n"]].plot()       # indexed by the loop's time t_s [s]
    rec.to_parquet("out/")                          # one .parquet file per table

Tables: ``state`` (every tick; the columns are listed in ``wpconsole_client.columns``), ``timing`` (every
tick: ``tick``, ``period_s``, ``compute_s``), ``events`` (the audit trail and the recorder's own events),
``faults`` (each change of the fault set: ``tick``, ``codes`` joined with ``;``, ``count``, ``messages``)
and ``command`` (each accepted command). Every table is indexed by the loop's time ``t_s``; for events the
recorder logged by wall clock it is the loop's time at that moment (the first ``/state`` message ties the
two clocks). ``metadata`` holds the file's metadata records by name; ``settings`` (the effective TOML the console
was served with, parsed), ``arm`` (its description) and ``calibration`` (the ``[calibration]`` table in force,
None without one) are read from them, each checked against its sha256 (``PROVENANCE``; None for a recording
made before consoles wrote them). Files cut short (a killed console) are read up to their last whole chunk.
Needs the ``data`` extra: ``pip install './client[data]'``.
"""

from __future__ import annotations

import hashlib
import json
import struct
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from wpconsole_client.columns import INDEX, JOINT_VECTORS, flatten_state, state_columns

#: The metadata records a console writes into each recording (``server.formats.provenance``): name -> format.
PROVENANCE = {"settings": "wpconsole.settings", "arm": "wpconsole.arm", "calibration": "wpconsole.calibration"}
#: The tables of a recording and the MCAP channel each comes from.
CHANNELS = {"state": "/state", "timing": "/timing", "events": "/events", "faults": "/faults", "command": "/command"}


@dataclass(frozen=True)
class RecordingTables:
    """The tables of one recording (see the module's docstring); ``path``: the file read."""

    path: Path
    state: pd.DataFrame
    timing: pd.DataFrame
    events: pd.DataFrame
    faults: pd.DataFrame
    command: pd.DataFrame
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def settings(self) -> dict[str, Any] | None:
        """The settings the console was served with (its TOML, parsed), None when the file does not say."""
        text = self._text("settings")
        return None if text is None else tomllib.loads(text)

    @property
    def arm(self) -> dict[str, Any] | None:
        """The arm's description (name, joints with their limits and drives, links' inertias ...)."""
        text = self._text("arm")
        return None if text is None else json.loads(text)  # type: ignore[no-any-return]

    @property
    def calibration(self) -> dict[str, Any] | None:
        """The ``[calibration]`` table in force (``calibrate identify``), None without one."""
        text = self._text("calibration")
        return tomllib.loads(text)["calibration"] if text else None

    def _text(self, what: str) -> str | None:
        record = self.metadata.get(PROVENANCE[what])
        if record is None or "text" not in record:
            return None
        if hashlib.sha256(record["text"].encode()).hexdigest() != record.get("sha256"):
            raise ValueError(f"{self.path}: its {PROVENANCE[what]} does not match its sha256 (the file was changed)")
        return record["text"]

    def tables(self) -> dict[str, pd.DataFrame]:
        return {name: getattr(self, name) for name in CHANNELS}

    def to_parquet(self, directory: str | Path) -> dict[str, Path]:
        """Write each table as ``<directory>/<file stem>.<table>.parquet`` (needs pyarrow); the paths by table."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        out = {}
        for name, frame in self.tables().items():
            out[name] = d / f"{self.path.stem}.{name}.parquet"
            _parquet_safe(frame).to_parquet(out[name])
        return out


def read_recording(path: str | Path) -> RecordingTables:
    """Read the MCAP recording at ``path`` into tables."""
    path = Path(path)
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in CHANNELS}
    times: dict[str, list[int]] = {name: [] for name in CHANNELS}
    by_topic = {topic: name for name, topic in CHANNELS.items()}
    metadata: dict[str, dict[str, str]] = {}
    for item in _records(path):
        if isinstance(item, Metadata):
            metadata[item.name] = dict(item.metadata)
            continue
        topic, log_time, msg = item
        name = by_topic.get(topic)
        if name is not None:
            rows[name].append(flatten_state(msg) if name == "state" else _flat(msg))
            times[name].append(log_time)
    arm = metadata.get(PROVENANCE["arm"], {}).get("text")
    state = _state_table(rows["state"], len(json.loads(arm)["joints"]) if arm else None)
    clock = _Clock(times["state"], rows["state"])
    t_of_tick = dict(zip(state["tick"], state.index, strict=True)) if "tick" in state else {}
    timing = zip(rows["timing"], clock.loop_times(times["timing"]), strict=True)
    timing_index = [t_of_tick.get(r.get("tick"), t) for r, t in timing]  # the same tick's t_s: joins exactly
    faults = zip(rows["faults"], clock.loop_times(times["faults"]), strict=True)
    faults_index = [r.get(INDEX, t) for r, t in faults]  # a fault message carries its tick's loop time
    return RecordingTables(
        path=path,
        state=state,
        timing=_table(rows["timing"], timing_index),
        events=_table(rows["events"], clock.loop_times(times["events"])),
        faults=_faults_table(rows["faults"], faults_index),
        command=_table(rows["command"], clock.loop_times(times["command"])),
        metadata=metadata,
    )


def _records(path: Path) -> Iterator[Metadata | tuple[str, int, dict[str, Any]]]:
    """Each message as (topic, log time [ns], decoded JSON), and each metadata record, in file order."""
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in channels:
                    yield channels[record.channel_id], record.log_time, json.loads(record.data)
                elif isinstance(record, Metadata):
                    yield record
        except (EndOfFile, RecordLengthLimitExceeded, struct.error):
            return  # a file cut short: everything up to its last complete chunk


class _Clock:
    """Log times [ns] to the loop's time [s]: the recorder stamps each tick at t0 + (t_s - t_s of the first)."""

    def __init__(self, state_times: list[int], state_rows: list[dict[str, Any]]) -> None:
        pairs = zip(state_times, state_rows, strict=True)
        first = next(((t, r[INDEX]) for t, r in pairs if r.get(INDEX) is not None), None)
        self._t0_ns: int = first[0] if first is not None else 0
        self._t0_s: float = first[1] if first is not None else 0.0

    def loop_times(self, log_times: list[int]) -> list[float]:
        return [self._t0_s + (t - self._t0_ns) * 1e-9 for t in log_times]


def _state_table(rows: list[dict[str, Any]], n_joints: int | None) -> pd.DataFrame:
    """The state table; ``n_joints`` from the recorded arm's description (None: counted in the first row)."""
    if n_joints is None:
        prefix = JOINT_VECTORS["q_rad"][0] + "_"
        n_joints = sum(1 for k in rows[0] if k.startswith(prefix)) if rows else 0
    order = state_columns(n_joints)
    frame = pd.DataFrame.from_records(rows)
    if frame.empty:
        return pd.DataFrame(columns=order, index=pd.Index([], name=INDEX, dtype=float))
    extra = [c for c in frame.columns if c not in order and c != INDEX]
    frame = frame.reindex(columns=[INDEX, *order, *extra])
    frame = frame.set_index(INDEX)
    return frame.infer_objects()


def _flat(msg: dict[str, Any]) -> dict[str, Any]:
    """One level of nesting into ``<key>_<subkey>`` columns; deeper values (and lists) as JSON text."""
    row: dict[str, Any] = {}
    for k, v in msg.items():
        if isinstance(v, dict):
            row.update({f"{k}_{sk}": json.dumps(sv) if isinstance(sv, dict | list) else sv for sk, sv in v.items()})
        elif isinstance(v, list):
            row[k] = json.dumps(v)
        else:
            row[k] = v
    return row


def _table(rows: list[dict[str, Any]], index: list[float]) -> pd.DataFrame:
    """A table indexed by the loop's time; a message's own ``t_s`` (the audit trail's: since the recording
    started) is kept as ``message_t_s``."""
    frame = pd.DataFrame.from_records(rows) if rows else pd.DataFrame()
    frame.index = pd.Index(index, name=INDEX, dtype=float)
    return frame.rename(columns={INDEX: "message_t_s"})


def _faults_table(rows: list[dict[str, Any]], index: list[float]) -> pd.DataFrame:
    out = []
    for r in rows:
        faults = json.loads(r.get("faults") or "[]")
        out.append(
            {
                "tick": r.get("tick"),
                "codes": ";".join(f.get("code", "") for f in faults),
                "count": len(faults),
                "messages": "; ".join(f.get("message", "") for f in faults),
            }
        )
    frame = pd.DataFrame.from_records(out, columns=["tick", "codes", "count", "messages"])
    frame.index = pd.Index(index, name=INDEX, dtype=float)
    return frame


def _parquet_safe(frame: pd.DataFrame) -> pd.DataFrame:
    """Columns of mixed kinds (an event field that is a number in one event and text in another) as text."""
    out = frame.copy()
    for c in out.columns:
        if out[c].dtype == object:
            kinds = {type(v) for v in out[c] if v is not None and v == v}
            if len(kinds) > 1:
                out[c] = [None if v is None else str(v) for v in out[c]]
    return out
