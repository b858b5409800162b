"""Keeping the control lock: a thread renews the lease every third of the console's ``lease_timeout_s``.

The console drops a lease (and holds the arm) after ``lease_timeout_s`` without a request from its holder;
a script that only reads, or waits, would lose it. ``LeaseKeeper`` renews from its own thread with its own
HTTP connection for as long as the ``control()`` block runs. When the console answers that the lease is not
the holder's (taken by force, expired, or a restarted console whose lock starts free), ``lost`` is set with
the console's words, and the script's next call raises ``LeaseLost``; the keeper never raises itself.
A console that does not answer is tried again at the next period (a standby takes over in < 1 s).
"""

from __future__ import annotations

import threading

import httpx

from wpconsole_client.errors import ConsoleError, error_for

#: The renewal period as a fraction of the console's lease timeout.
RENEW_FRACTION = 1.0 / 3.0


class LeaseKeeper:
    """Renews ``lease`` at ``url`` every ``period_s``. ``renewals``: answered renewals; ``reason``: why it was lost."""

    def __init__(self, url: str, headers: dict[str, str], lease: str, period_s: float) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = period_s
        self.lease = lease
        self.renewals = 0
        self.reason: str | None = None
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._http = httpx.Client(
            base_url=url, headers={**headers, "X-Control-Lease": lease}, timeout=max(1.0, min(period_s, 5.0))
        )
        self._thread = threading.Thread(target=self._run, name="wpconsole-lease", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the renewals (at once: the thread waits on an event) and close the connection."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(self._http.timeout.read or 5.0)
        self._http.close()

    def mark_lost(self, reason: str) -> None:
        """The lease is gone (the keeper saw it, or a call of the script did)."""
        if not self.lost.is_set():
            self.reason = reason
            self.lost.set()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                r = self._http.post("/api/control/renew")
            except httpx.HTTPError:
                continue  # no answer: a console restarting; its successor will say the lease is gone
            if r.status_code == 200:
                self.renewals += 1
                continue
            if r.status_code in (401, 403, 409):
                self.mark_lost(str(_error(r)))
                return

    def __repr__(self) -> str:
        return f"LeaseKeeper(period_s={self.period_s:g}, renewals={self.renewals}, lost={self.lost.is_set()})"


def _error(r: httpx.Response) -> ConsoleError:
    try:
        body = r.json()
    except ValueError:
        body = {"detail": r.text}
    return error_for(r.status_code, body, method="POST", path="/api/control/renew", holding_lease=True)
