"""Mending a recording a killed recorder left unfinished (no summary, no footer: ``make_reader`` cannot open it).

``repair(path)`` reads the file record by record up to its last complete one (a chunk cut short, a record cut in
its length: the rest is what was lost) and writes everything before it again, metadata (what made the recording)
included, with a ``recovered`` event on ``/events`` saying how much it kept and dropped, and the summary; the new
file replaces the old one by rename (a crash during the repair leaves the unfinished file as it was). Like
``mcap recover``. A file a live recorder holds (its ``flock``, ``server.recorder.reserved_file``) is never
touched. ``repair_unfinished(directory)`` does it for every unfinished ``*.mcap`` there: the recorder runs it at
start, ``wpconsole recordings repair FILE`` by hand.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from server.formats.durable import TMP_SUFFIX, Staged
from server.formats.recording import SCHEMAS

log = logging.getLogger("wpconsole.recorder")

MAGIC = b"\x89MCAP0\r\n"
#: The repaired file's chunks (as the recorder writes them, ``server.recorder.writer.CHUNK_SIZE``).
CHUNK_SIZE = 256 * 1024
EVENTS = "/events"
#: What a cut file may end in: a record or chunk cut short (McapError, struct.error), a chunk that does not
#: decompress (zstandard's own error: any Exception then).
_CUT = (McapError, struct.error, Exception)


class Busy(Exception):
    """A live recorder is writing the file (it holds its lock)."""


@dataclass(frozen=True)
class Repaired:
    """What a repair kept: messages, of them /state samples, the bytes of the file before and after the cut."""

    path: Path
    messages: int
    states: int
    kept_bytes: int
    lost_bytes: int


def unfinished(path: Path) -> bool:
    """The file has no footer's magic at its end (finished recordings do); ValueError when it is not MCAP."""
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise ValueError(f"{path} is not an MCAP file (no MCAP magic at its start)")
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(MAGIC):
            return True
        f.seek(-len(MAGIC), os.SEEK_END)
        return f.read() != MAGIC


class _Copy:
    """The records of the old file into a new writer: schemas and channels once each, ids as the writer gives."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        self.topics: dict[int, str] = {}
        self.messages = self.states = 0
        self.last_log_ns = self.first_log_ns = 0

    def add(self, record: Any) -> None:
        w = self.writer
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = w.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema = self.schemas.get(record.schema_id, 0)
            self.channels[record.id] = w.register_channel(
                record.topic, record.message_encoding, schema, record.metadata
            )
            self.topics[self.channels[record.id]] = record.topic
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, record.metadata)
        elif isinstance(record, Message) and record.channel_id in self.channels:
            channel = self.channels[record.channel_id]
            w.add_message(channel, record.log_time, record.data, record.publish_time, record.sequence)
            self.first_log_ns = self.first_log_ns or record.log_time
            self.last_log_ns = max(self.last_log_ns, record.log_time)
            self.messages += 1
            self.states += self.topics[channel] == "/state"

    def events_channel(self) -> int:
        for channel, topic in self.topics.items():
            if topic == EVENTS:
                return channel
        name, schema = SCHEMAS[EVENTS]
        sid = self.writer.register_schema(name, SchemaEncoding.JSONSchema, json.dumps(schema).encode())
        return self.writer.register_channel(EVENTS, MessageEncoding.JSON, sid)


def _records(f: IO[bytes], size: int) -> Any:
    """(record, offset after it) of every complete record, chunks whole; stops at the first one cut short."""
    reader = StreamReader(f, emit_chunks=True, record_size_limit=size)
    with contextlib.suppress(*_CUT):
        for record in reader.records:
            if isinstance(record, Chunk):
                inner = breakup_chunk(record)  # a chunk that does not decompress ends the file here
                yield from ((r, None) for r in inner)
            yield record, f.tell()


def repair(path: Path) -> Repaired | None:
    """Mend ``path`` (module doc); None when it was finished. ValueError when it is not an MCAP file, ``Busy`` when
    a live recorder holds it, OSError when the new file cannot be written (the old one is then left as it was)."""
    path = Path(path)
    if not unfinished(path):
        return None
    with open(path, "rb") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise Busy(f"{path} is being written by a running recorder") from None
        size = os.fstat(f.fileno()).st_size
        tmp = path.with_name(f"{path.name}{TMP_SUFFIX}{os.getpid()}")
        try:
            with open(tmp, "wb") as out:
                copy, kept = _copy(f, size, Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD))
                out.flush()
                os.fsync(out.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    Staged(path, tmp).commit()
    log.warning("recovered %s: %d messages kept, %d bytes after the cut dropped", path, copy.messages, size - kept)
    return Repaired(path, copy.messages, copy.states, kept, size - kept)


def _copy(f: IO[bytes], size: int, writer: Writer) -> tuple[_Copy, int]:
    """Every complete record of ``f`` into ``writer``, a ``recovered`` event, the summary; the copy and the bytes
    of ``f`` it kept. ValueError when not even the header is complete."""
    copy = _Copy(writer)
    kept = 0
    started = False
    for record, end in _records(f, size):
        if isinstance(record, Header):
            writer.start(record.profile, record.library)
            started = True
        elif started:
            copy.add(record)
        kept = end if end is not None else kept
    if not started:
        raise ValueError(f"{f.name} has no complete MCAP header: nothing to recover")
    event = {"event": "recovered", "messages": copy.messages, "states": copy.states, "kept_bytes": kept}
    event |= {
        "lost_bytes": size - kept,
        "wall_time_s": time.time(),
        "t_s": (copy.last_log_ns - copy.first_log_ns) / 1e9,
    }
    t_ns = copy.last_log_ns + 1
    writer.add_message(copy.events_channel(), t_ns, json.dumps(event).encode(), t_ns, 0)
    writer.finish()
    return copy, kept


def repair_unfinished(directory: Path) -> list[Repaired]:
    """Repair every unfinished recording in ``directory`` nobody writes (logged; a file that fails is left)."""
    done = []
    for path in sorted(Path(directory).glob("*.mcap")):
        try:
            if (r := repair(path)) is not None:
                done.append(r)
        except Busy:
            continue
        except (ValueError, OSError) as exc:
            log.error("could not repair %s: %s", path, exc)
    return done
