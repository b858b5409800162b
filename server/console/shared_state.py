"""The state text the telemetry viewers share: one decode and one ``json.dumps`` per ``PERIOD_S``, however many.

Each new tick costs the console a decode of the shared-memory sample and a JSON encoding (~0.2 ms together): per
tick and 50 viewers at 100 Hz, that was a fifth of a core on the event loop, and with the machine loaded the loop
fell behind the heartbeat. A viewer asks at most 100 times a second (``server.console.ws.RATE_BOUNDS_HZ``), so the
newest state refreshed every ``PERIOD_S`` (twice that rate) is as fresh as any of them can tell.
"""

from __future__ import annotations

import time

from server.console.hub import Hub

#: The shared text is made again once it is this old [s].
PERIOD_S = 0.005


class SharedState:
    """The newest state's JSON for the viewers of ``hub`` (the event loop's thread only: no lock)."""

    def __init__(self, hub: Hub, period_s: float = PERIOD_S) -> None:
        self.hub = hub
        self.period_s = period_s
        self._text: str | None = None
        self._at = -float("inf")

    def text(self) -> str | None:
        """The state of the newest tick as JSON (at most ``period_s`` old), None before the first tick."""
        now = time.monotonic()
        if now - self._at >= self.period_s:
            snap = self.hub.latest()
            if snap is None:
                return None
            self._text, self._at = self.hub.state_json(snap), now
        return self._text
