"""What the live publishers (Foxglove, Zenoh) share: one feeder thread at a chosen rate, and the hub's events.

``Feeder(latest, rate_hz, publish)`` runs one thread that wakes at ``rate_hz`` on an absolute schedule (a late
wake-up does not shift the ones after it), takes the newest snapshot (``latest()``, never a per-tick callback)
and calls ``publish(snap)`` once when it is new. ``EventTee`` wraps the hub's ``RecordingStore`` so each
``/events`` message the hub writes to the recordings also reaches the live publishers (the hub stays as it is).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controller.types import Snapshot
from server.console.seams import RecordingStore
from server.formats.recording import RecordingInfo
from server.settings import LIVE_RATE_BOUNDS_HZ

log = logging.getLogger("wpconsole.live")


class Feeder:
    """One thread: every 1/``rate_hz`` s the newest snapshot, published once if it is new."""

    def __init__(
        self, name: str, latest: Callable[[], Snapshot | None], rate_hz: float, publish: Callable[[Snapshot], None]
    ) -> None:
        lo, hi = LIVE_RATE_BOUNDS_HZ
        if not lo <= rate_hz <= hi:
            raise ValueError(f"rate_hz must be within [{lo:g}, {hi:g}] Hz, got {rate_hz!r}")
        self.name = name
        self.period_s = 1.0 / rate_hz
        self._latest = latest
        self._publish = publish
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: Publications so far (a snapshot published once counts once) and the last one's tick.
        self.published = 0
        self.last_tick = -1
        self.errors = 0

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        next_s = time.monotonic()
        while True:
            next_s += self.period_s
            now = time.monotonic()
            if next_s < now - self.period_s:  # more than a period behind (a stall): skip, do not burst
                next_s = now
            if self._stop.wait(max(0.0, next_s - now)):
                return
            snap = self._latest()
            if snap is None or snap.tick == self.last_tick:
                continue
            self.last_tick = snap.tick
            try:
                self._publish(snap)
                self.published += 1
            except Exception:  # a publisher's failure must not end the feed; logged once per 100
                self.errors += 1
                if self.errors % 100 == 1:
                    log.exception("%s: publishing failed (%d times)", self.name, self.errors)


class EventTee:
    """A ``RecordingStore`` that forwards everything to ``inner`` and also hands each ``/events`` message
    to ``sinks`` (the live publishers' ``event``)."""

    def __init__(self, inner: RecordingStore, sinks: list[Callable[[dict[str, Any]], None]]) -> None:
        self.inner = inner
        self.sinks = sinks

    def log(self, topic: str, message: dict[str, Any]) -> None:
        self.inner.log(topic, message)
        if topic == "/events":
            for sink in self.sinks:
                try:
                    sink(message)
                except Exception:
                    log.exception("a live /events sink failed")

    def start(self, name: str | None = None) -> RecordingInfo:
        return self.inner.start(name)

    def stop(self, rec_id: str) -> RecordingInfo | None:
        return self.inner.stop(rec_id)

    def get(self, rec_id: str) -> RecordingInfo | None:
        return self.inner.get(rec_id)

    def list(self) -> list[RecordingInfo]:
        return self.inner.list()

    def mcap_path(self, rec_id: str) -> Path | None:
        return self.inner.mcap_path(rec_id)

    def csv_path(self, rec_id: str) -> Path | None:
        return self.inner.csv_path(rec_id)

    def stop_all(self) -> None:
        self.inner.stop_all()


def fault_event(previous: tuple[str, ...] | None, snap: Snapshot) -> tuple[tuple[str, ...], dict[str, Any] | None]:
    """The stop latch and fault codes of ``snap``, and a ``faults`` event when they differ from ``previous``
    (None: the first snapshot, no event)."""
    codes = ("stopped" if snap.stopped else "", *(f.code for f in snap.faults))
    if previous is None or codes == previous:
        return codes, None
    faults = [{"code": f.code, "message": f.message} for f in snap.faults]
    return codes, {"event": "faults", "tick": snap.tick, "t_s": snap.t_s, "stopped": snap.stopped, "faults": faults}
