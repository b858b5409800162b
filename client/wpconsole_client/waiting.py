"""Waiting on the state stream: ``wait_until(predicate)`` and ``settle()``'s condition.

Both consoles run these over their ``stream()``: the first state for which the predicate holds is
returned, ``WaitTimeout`` (with the last state seen) after ``timeout_s`` of wall time.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from wpconsole_client.types import State

Predicate = Callable[[State], object]

#: ``settle()``'s defaults: the hand moved less than ``SETTLE_TOL_M`` on every axis over ``SETTLE_WINDOW_S``.
SETTLE_TOL_M = 2e-5
SETTLE_WINDOW_S = 0.3


class Settled:
    """A predicate: the hand (``ee_position_m``) stayed within ``tol_m`` on every axis over the last
    ``window_s`` of the loop's time (``t_s``, so a lagging machine does not shorten the window)."""

    def __init__(self, tol_m: float = SETTLE_TOL_M, window_s: float = SETTLE_WINDOW_S) -> None:
        if not tol_m > 0 or not window_s > 0:
            raise ValueError(f"tol_m and window_s must be > 0, got {tol_m!r}, {window_s!r}")
        self.tol_m, self.window_s = tol_m, window_s
        self._seen: deque[tuple[float, tuple[float, float, float]]] = deque()

    def __call__(self, state: State) -> bool:
        p = state.ee_position_m
        if state.t_s is None or p[0] is None or p[1] is None or p[2] is None:
            self._seen.clear()  # a reading that is not finite: start over
            return False
        seen = self._seen
        seen.append((state.t_s, (p[0], p[1], p[2])))
        while seen and seen[0][0] < state.t_s - self.window_s:
            seen.popleft()
        if not seen or state.t_s - seen[0][0] < self.window_s * 0.9:
            return False  # not yet a whole window (at 50 Hz, 0.3 s holds 15 samples)
        return all(max(x[i] for _, x in seen) - min(x[i] for _, x in seen) <= self.tol_m for i in range(3))

    def reset(self) -> None:
        self._seen.clear()


def describe(predicate: Predicate) -> str:
    return getattr(predicate, "__name__", None) or type(predicate).__name__
