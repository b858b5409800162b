"""Taught paths: recorded on the console side from the state stream, kept as JSON files (issue 12).

``TeachStore`` keeps one file per path in its directory (setting ``teach_dir``, default
``<recordings_dir>/teach``): ``<id>.json`` = ``{"id", "name", "created_s", "t_s": [...], "position_m":
[[x, y, z], ...]}``, written atomically and durably (a fsynced temporary file in the same directory, then a
rename: ``server.formats.durable``), so a crash leaves the old file or the new one, never half of one; a disk that
cannot take it is a 507 naming the directory (no temporary left), and the path stays with the teacher until a
later stop saves it. Ids are 8 lowercase hex digits (a random
32-bit key: the number the replay carries to the control process, ``controller.commands.replay_id``).

``Teacher`` records one path at a time: a console thread reads the newest snapshot every
``SAMPLE_PERIOD_S`` and keeps the measured hand position (``Step.ee_position_m``) with the loop's time
whenever that advanced; it stops by itself after ``MAX_TEACH_S`` (the replay buffer's length). The tick is
never touched: teaching costs the loop nothing.
"""

from __future__ import annotations

import json
import math
import re
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from controller.commands import MAX_REPLAY_POINTS, REPLAY_RATE_HZ, replay_id
from controller.types import Snapshot
from server.errors import Refused, storage_error
from server.formats.durable import write_atomic
from web.teach_port import PathInfo

ID_PATTERN = re.compile(r"^[0-9a-f]{8}$")
#: A path's name: what it may contain, 1-64 characters.
NAME_PATTERN = r"^[A-Za-z0-9 _.-]{1,64}$"
#: How often the teacher reads the newest snapshot [s] (100 Hz; replay resamples at REPLAY_RATE_HZ).
SAMPLE_PERIOD_S = 0.01
#: Longest path that can be taught [s]: what the loop's replay buffer holds.
MAX_TEACH_S = (MAX_REPLAY_POINTS - 1) / REPLAY_RATE_HZ


@dataclass(frozen=True)
class TaughtPath:
    """A taught path: its info, times from its start [s] (N,) and hand positions [m] (N, 3)."""

    info: PathInfo
    t_s: np.ndarray
    position_m: np.ndarray


class StateSource(Protocol):
    def latest(self) -> Snapshot | None: ...


def resample(t_s: np.ndarray, position_m: np.ndarray, rate_hz: float = REPLAY_RATE_HZ) -> np.ndarray:
    """The positions (M, 3) at ``rate_hz`` from t_s[0] to the last sample (linear; M >= 2)."""
    t = np.asarray(t_s, dtype=float) - float(t_s[0])
    n = max(2, math.floor(t[-1] * rate_hz + 1e-9) + 1)
    grid = np.minimum(np.arange(n) / rate_hz, t[-1])
    return np.stack([np.interp(grid, t, position_m[:, i]) for i in range(3)], axis=1)


class TeachStore:
    """The taught paths in ``directory`` (thread-safe)."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._mutex = threading.Lock()

    def _file(self, path_id: str) -> Path | None:
        return self.directory / f"{path_id}.json" if ID_PATTERN.match(path_id) else None

    def new_id(self) -> str:
        while True:
            path_id = replay_id(secrets.randbits(32))
            f = self._file(path_id)
            if f is not None and not f.exists():
                return path_id

    def save(self, path_id: str, name: str, t_s: list[float], position_m: list[list[float]]) -> PathInfo:
        f = self._file(path_id)
        if f is None:
            raise ValueError(f"id must match {ID_PATTERN.pattern}, got {path_id!r}")
        doc = {"id": path_id, "name": name, "created_s": time.time(), "t_s": t_s, "position_m": position_m}
        try:
            with self._mutex:
                write_atomic(f, json.dumps(doc, allow_nan=False).encode())
        except OSError as exc:
            raise storage_error(f"the taught path {path_id!r}", exc) from None
        return _info(doc)

    def get(self, path_id: str) -> TaughtPath | None:
        doc = self._read(path_id)
        if doc is None:
            return None
        return TaughtPath(_info(doc), np.asarray(doc["t_s"], dtype=float), np.asarray(doc["position_m"], dtype=float))

    def list(self) -> list[PathInfo]:
        out = []
        for f in sorted(self.directory.glob("*.json")):
            doc = self._read(f.stem)
            if doc is not None:
                out.append(_info(doc))
        return sorted(out, key=lambda i: i.created_s)

    def delete(self, path_id: str) -> bool:
        f = self._file(path_id)
        with self._mutex:
            if f is None or not f.is_file():
                return False
            f.unlink()
            return True

    def _read(self, path_id: str) -> dict[str, Any] | None:
        f = self._file(path_id)
        if f is None:
            return None
        try:
            doc = json.loads(f.read_text())
            n = len(doc["t_s"])
            if n < 1 or len(doc["position_m"]) != n or not isinstance(doc["name"], str):
                return None
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return doc  # type: ignore[no-any-return]


def _info(doc: dict[str, Any]) -> PathInfo:
    t = doc["t_s"]
    return PathInfo(doc["id"], doc["name"], float(t[-1] - t[0]), len(t), float(doc.get("created_s", 0.0)))


class Teacher:
    """Records one path at a time from ``source``'s snapshots into ``store``."""

    def __init__(self, store: TeachStore, source: StateSource) -> None:
        self.store = store
        self.source = source
        self._mutex = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._id = ""
        self._name = ""
        self._t: list[float] = []
        self._p: list[list[float]] = []
        #: A path stopped whose file the disk refused: kept until a later ``stop()`` saves it.
        self._unsaved = False

    @property
    def teaching(self) -> str | None:
        """The id of the path being taught, or None."""
        return self._id if self._thread is not None else None

    def start(self, name: str) -> str:
        """Start teaching ``name`` (ValueError on a bad name, ``Refused`` while one is being taught or one taught
        is not saved yet)."""
        if not isinstance(name, str) or not re.match(NAME_PATTERN, name):
            raise ValueError(f"name must match {NAME_PATTERN}, got {name!r}")
        with self._mutex:
            if self._thread is not None:
                raise Refused(f"path {self._id!r} is being taught: stop it first")
            if self._unsaved:
                raise Refused(f"path {self._id!r} is not saved yet (the disk refused it): stop again to save it")
            self._id, self._name, self._t, self._p = self.store.new_id(), name, [], []
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="teach", daemon=True)
            self._thread.start()
            return self._id

    def stop(self) -> PathInfo:
        """Stop teaching and save the path (``Refused`` when none is taught or it has under 2 samples). When the
        disk refuses it (``InsufficientStorage``, 507) the path is kept here: the next ``stop()`` saves it."""
        with self._mutex:
            thread = self._thread
            if thread is None and not self._unsaved:
                raise Refused("no path is being taught")
            if thread is not None:
                self._stop.set()
                thread.join(2.0)
                self._thread = None
            if len(self._t) < 2:
                raise Refused("the path has fewer than 2 samples: nothing was saved")
            t0 = self._t[0]
            self._unsaved = True
            info = self.store.save(self._id, self._name, [t - t0 for t in self._t], self._p)
            self._unsaved = False
            return info

    def _run(self) -> None:
        last_t = -math.inf
        while not self._stop.wait(SAMPLE_PERIOD_S):
            snap = self.source.latest()
            if snap is None or not math.isfinite(snap.t_s) or snap.t_s <= last_t:
                continue
            p = snap.step.ee_position_m
            if not np.all(np.isfinite(p)):
                continue
            if self._t and snap.t_s - self._t[0] > MAX_TEACH_S:
                return  # full: stop() saves what the replay buffer can hold
            last_t = snap.t_s
            self._t.append(float(snap.t_s))
            self._p.append([float(p[0]), float(p[1]), float(p[2])])
