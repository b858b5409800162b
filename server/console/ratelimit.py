"""Failed authentication slowed per client address: at most ``per_minute`` wrong tokens in any 60 s, then 429.

``FailureLimit.check(address)`` raises ``TooManyFailures`` (429, ``Retry-After`` in whole seconds until the oldest
counted failure is a minute old) while ``address`` has ``per_minute`` failures within the window; ``failed(address)``
counts one. An address that is refused gets no answer about its token at all, the right one included, so guessing
costs a minute per ``per_minute`` tries; another address is not affected (a lab's operator is never locked out by
someone else's guessing). Thread-safe; memory is bounded: at most ``max_addresses`` addresses are remembered (the
one idle longest is forgotten first), each with at most ``per_minute`` times.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

from server.errors import PortError

#: The window failures are counted in [s].
WINDOW_S = 60.0
#: Addresses remembered at once (``FailureLimit``).
MAX_ADDRESSES = 10_000


class TooManyFailures(PortError):
    """Too many failed authentications from one address (429); ``retry_after_s``: when to try again [s]."""

    status = 429

    def __init__(self, reason: str, retry_after_s: int) -> None:
        super().__init__(reason)
        self.retry_after_s = retry_after_s

    @property
    def headers(self) -> dict[str, str]:
        """The response's extra headers: ``Retry-After``."""
        return {"Retry-After": str(self.retry_after_s)}


class FailureLimit:
    """Counts failures per address over a sliding ``window_s`` (module doc). clock: monotonic seconds."""

    def __init__(
        self,
        per_minute: int,
        *,
        window_s: float = WINDOW_S,
        clock: Callable[[], float] = time.monotonic,
        max_addresses: int = MAX_ADDRESSES,
    ) -> None:
        if per_minute < 1:
            raise ValueError(f"per_minute must be >= 1, got {per_minute!r}")
        self.per_minute = per_minute
        self.window_s = window_s
        self.clock = clock
        self.max_addresses = max_addresses
        self._failures: dict[str, deque[float]] = {}
        self._mutex = threading.Lock()

    def _recent(self, address: str, now: float) -> deque[float] | None:
        times = self._failures.get(address)
        if times is None:
            return None
        while times and now - times[0] >= self.window_s:
            times.popleft()
        if not times:
            del self._failures[address]
            return None
        return times

    def check(self, address: str) -> None:
        """TooManyFailures while ``address`` has ``per_minute`` failures within the window."""
        with self._mutex:
            now = self.clock()
            times = self._recent(address, now)
            if times is None or len(times) < self.per_minute:
                return
            retry_s = max(1, math.ceil(times[0] + self.window_s - now))
        raise TooManyFailures(
            f"too many failed authentications from {address}: {self.per_minute} per minute; retry in {retry_s} s",
            retry_s,
        )

    def failed(self, address: str) -> None:
        """Count one failure of ``address`` (the oldest is dropped beyond ``per_minute``: only those matter)."""
        with self._mutex:
            now = self.clock()
            times = self._recent(address, now)
            if times is None:
                if len(self._failures) >= self.max_addresses:
                    del self._failures[next(iter(self._failures))]
                times = self._failures[address] = deque(maxlen=self.per_minute)
            else:  # most recently failed last: the dict's order is the eviction order
                del self._failures[address]
                self._failures[address] = times
            times.append(now)

    def failures(self, address: str) -> int:
        """Failures of ``address`` counted within the window now."""
        with self._mutex:
            times = self._recent(address, self.clock())
            return 0 if times is None else len(times)
