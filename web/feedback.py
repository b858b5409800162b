"""What the page tells one browser about its own actions, and the page's counters.

``Feedback.refuse`` shows a refusal to the browser that asked (a notification) and counts it in
``PageStats.refused``. ``Feedback.expect`` keeps the future of a command sent for a browser; the update thread
calls ``show_answers`` each pass, which shows a refusal by the control loop (e.g. enable while faulted), or a
command the loop did not answer within ANSWER_TIMEOUT_S, to that browser in the same way. A refusal that says
faults are active is shown with those faults (``with_faults``): the reason, not just that there is one.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Literal

import viser

from controller.types import Snapshot
from web.session import Session, Sessions

#: A command the loop has not answered within this long is reported as unanswered [s].
ANSWER_TIMEOUT_S = 5.0
MAX_REFUSED_KEPT = 500
NOTIFICATION_S = 5.0
#: The notification colours the page uses (a subset of viser's).
NotifyColor = Literal["red", "green", "orange"]


@dataclass
class PageStats:
    """Counters of the update thread (for tests and the bench): frames pushed, refused actions."""

    #: Passes of the update thread that showed a snapshot (a scene frame or a mirror of the inputs).
    updates: int = 0
    scene_frames: int = 0
    plot_frames: int = 0
    #: Plot windows not sent to a browser that was behind (``web.delivery``).
    plots_held: int = 0
    #: CPU time the update thread spent on frames and mirroring [s] (thread time, not wall time).
    busy_s: float = 0.0
    refused: list[tuple[int, str]] = field(default_factory=list)


def notify(
    s: Session | None, title: str, body: str, color: NotifyColor = "red", close_s: float | None = NOTIFICATION_S
) -> viser.NotificationHandle | None:
    """A notification in the browser of ``s`` (none without a session), closing after ``close_s`` (None: when
    the operator closes it, or the page removes it); its handle."""
    if s is None:
        return None
    return s.client.add_notification(title, body, color=color, auto_close_seconds=close_s)


def with_faults(reason: str, snap: Snapshot | None) -> str:
    """``reason``, and the active faults of ``snap`` when it says there are faults without naming them."""
    if snap is None or not snap.faults or "faults are active" not in reason:
        return reason
    return f"{reason} ({'; '.join(f'{f.code}: {f.message}' for f in snap.faults)})"


@dataclass(frozen=True)
class _Sent:
    client_id: int
    what: str
    future: Future[None]
    sent_s: float  # monotonic


class Feedback:
    """Refusals and the loop's answers, each shown to the browser it concerns."""

    def __init__(self, sessions: Sessions, stats: PageStats, latest: Callable[[], Snapshot | None]) -> None:
        self.sessions = sessions
        self.stats = stats
        self.latest = latest
        #: Commands sent and not yet answered by the loop (appended by callbacks, read by the update thread).
        self._pending: deque[_Sent] = deque()

    def refuse(self, client_id: int, s: Session | None, reason: str) -> None:
        """Count the refusal and show it to ``s`` (the session of ``client_id``, None when it left)."""
        refused = self.stats.refused
        refused.append((client_id, reason))
        if len(refused) > 2 * MAX_REFUSED_KEPT:
            del refused[:-MAX_REFUSED_KEPT]
        notify(s, "Refused", reason)

    def expect(self, client_id: int, what: str, future: Future[None]) -> None:
        """Watch the loop's answer to a command ``what`` sent for ``client_id``."""
        self._pending.append(_Sent(client_id, what, future, time.monotonic()))

    def show_answers(self, now: float) -> None:
        """Show the loop's refusals of commands sent from this page to the browser that sent them."""
        pending = self._pending
        for _ in range(len(pending)):
            sent = pending.popleft()
            if not sent.future.done():
                if now - sent.sent_s < ANSWER_TIMEOUT_S:
                    pending.append(sent)
                else:
                    self._refuse_id(sent.client_id, f"{sent.what}: the control loop did not answer")
                continue
            exc = sent.future.exception()
            if exc is not None:
                reason = with_faults(str(exc.args[0] if exc.args else exc), self.latest())
                self._refuse_id(sent.client_id, f"{sent.what}: {reason}")

    def _refuse_id(self, client_id: int, reason: str) -> None:
        self.refuse(client_id, self.sessions.get(client_id), reason)
