"""The thread that takes the control lock back from a silent holder (``ControlLock.expire``) and tells the hub,
which then holds the arm (disabled) and writes the expiry into the trail."""

from __future__ import annotations

import threading
from collections.abc import Callable

from server.console.auth import ControlLock


class LeaseWatcher:
    """A thread that expires ``lock``'s lease after its inactivity timeout and calls ``on_expired(owner)``."""

    def __init__(self, lock: ControlLock, on_expired: Callable[[str], None]) -> None:
        self._lock = lock
        self._on_expired = on_expired
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="lease-watcher", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        period = min(0.1, self._lock.timeout_s / 10)
        while not self._stop.wait(period):
            expired = self._lock.expire()
            if expired is not None:
                self._on_expired(expired.owner)
