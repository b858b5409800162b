"""How the loop's thread keeps time: absolute deadlines on a monotonic clock, no burst after missed slots, and
SCHED_FIFO where the OS allows it. ``tick()`` itself knows nothing of threads (tests tick it by hand)."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


def set_realtime(priority: int | None) -> str | None:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux; needs CAP_SYS_NICE); None when granted or not asked
    for, else why it was refused."""
    if priority is None:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError, ValueError) as exc:
        return f"SCHED_FIFO {priority} refused: {exc}"
    return None


def run_paced(
    tick: Callable[[], object],
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    period_s: float | None,
    running: threading.Event,
) -> None:
    """Call ``tick`` while ``running`` is set: every ``period_s`` of ``clock`` (absolute deadlines; after missed whole
    slots the next deadline is now, no catching up in a burst), or back to back when ``period_s`` is None."""
    next_t = clock()
    while running.is_set():
        if period_s is not None:
            now = clock()
            if next_t > now:
                sleep(next_t - now)
            elif now - next_t > period_s:
                next_t = now  # missed whole slots: do not try to catch up in a burst
        tick()
        if period_s is not None:
            next_t += period_s


class LoopThread:
    """One daemon thread running ``target(running)`` until ``stop`` (at most once at a time)."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, target: Callable[[threading.Event], None]) -> None:
        if self._thread is not None:
            raise RuntimeError("loop already started")
        self._running.set()
        self._thread = threading.Thread(target=target, args=(self._running,), name=self._name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float) -> None:
        """Ask the target to return after its current tick and wait for it (at most ``timeout_s``)."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()
