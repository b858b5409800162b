"""The recordings of one console: at most ``MAX_RUNNING`` at once, each a ``server.recorder.writer.Recording``
of the same snapshot source, started, stopped and listed by id (``server.console.seams.RecordingStore``).

A start the disk cannot hold (the file, its reserve) is ``InsufficientStorage`` (507) naming the directory, at
once, and leaves nothing; a recording that fails later (a full disk) is ``failed`` with its reason, and every
other running recording gets a ``recording_failed`` event naming it."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from controller.types import ControlStatus
from server.errors import InsufficientStorage, Refused
from server.formats.foxglove import ArmFrames
from server.formats.recording import ID_PATTERN, RecordingInfo, csv_file, mcap_file
from server.recorder.writer import MAX_RUNNING, QUEUE_DEPTH, RESERVE_BYTES, Recording, SnapshotSource


class Recordings:
    """All recordings of this server in ``directory`` (created). Thread-safe for the REST handlers.

    Implements ``server.console.seams.RecordingStore`` (frozen ``RecordingInfo`` values out)."""

    def __init__(
        self,
        directory: Path,
        loop: SnapshotSource,
        control: Callable[[], ControlStatus],
        queue_depth: int = QUEUE_DEPTH,
        frames: ArmFrames | None = None,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        self.queue_depth = queue_depth
        #: The MCAP metadata records every recording starts with (``server.formats.provenance``; None: none).
        self.metadata = metadata
        #: The arm's frames for Foxglove's /tf (None: no /tf, /hand_force, /robot_description channels).
        self.frames = frames
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._loop = loop
        self._control = control
        self._recs: dict[str, Recording] = {}
        self._mutex = threading.Lock()

    def start(self, name: str | None = None) -> RecordingInfo:
        label = name or "rec"
        if not ID_PATTERN.match(label):
            raise ValueError(f"name must match {ID_PATTERN.pattern}, got {name!r}")
        with self._mutex:
            running = sum(1 for r in self._recs.values() if r.running)
            if running >= MAX_RUNNING:
                raise Refused(f"{running} recordings are running (at most {MAX_RUNNING}): stop one first")
            stamp = time.strftime("%Y%m%d-%H%M%S")
            rec_id = f"{stamp}-{label}"
            n = 1
            while rec_id in self._recs or (self.directory / f"{rec_id}.mcap").exists():
                n += 1
                rec_id = f"{stamp}-{label}-{n}"
            path = self.directory / f"{rec_id}.mcap"
            try:
                rec = Recording(
                    rec_id, label, path, self._loop, self._control, self.queue_depth, self.frames, self.metadata,
                    on_failed=self._failed,
                )  # fmt: skip
            except OSError as exc:
                where = exc.filename or self.directory
                raise InsufficientStorage(
                    f"the recording cannot start in {where}: {exc.strerror or exc} (it keeps {RESERVE_BYTES} bytes"
                    " free for its end); nothing was written"
                ) from None
            self._recs[rec_id] = rec
            return rec.info()

    def _failed(self, rec: Recording, reason: str) -> None:
        """``rec`` failed: the other running recordings get the event, naming it and why."""
        for other in list(self._recs.values()):
            if other is not rec and other.running:
                other.log("/events", {"event": "recording_failed", "id": rec.id, "reason": reason})

    def get(self, rec_id: str) -> RecordingInfo | None:
        rec = self._recs.get(rec_id)
        return None if rec is None else rec.info()

    def stop(self, rec_id: str) -> RecordingInfo | None:
        rec = self._recs.get(rec_id)
        if rec is None:
            return None
        rec.stop()
        return rec.info()

    def list(self) -> list[RecordingInfo]:
        return [r.info() for r in self._recs.values()]

    def log(self, topic: str, message: dict[str, Any]) -> None:
        """Send a /command or /events message to every running recording."""
        for rec in list(self._recs.values()):
            if rec.running:
                rec.log(topic, message)

    def stop_all(self) -> None:
        for rec in list(self._recs.values()):
            rec.stop()

    def mcap_path(self, rec_id: str) -> Path | None:
        return mcap_file(self.directory, rec_id)

    def csv_path(self, rec_id: str) -> Path | None:
        return csv_file(self.directory, rec_id, self.get(rec_id))
