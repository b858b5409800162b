"""Snapshots handed from the loop's thread to readers that must see every tick (the recorders): bounded
queues that never block the producer, and the fan-out that fills them."""

from __future__ import annotations

from collections import deque

from controller.types import Snapshot


class Subscription:
    """A bounded FIFO of snapshots filled by the loop thread; the loop never blocks on it.

    ``maxlen``: capacity in snapshots; when full, the new snapshot is dropped and ``drops`` counts it.
    ``deque.append``/``popleft`` are atomic in CPython, so no lock is taken on the hot path.
    """

    def __init__(self, maxlen: int) -> None:
        if maxlen < 1:
            raise ValueError(f"maxlen must be >= 1, got {maxlen}")
        self.maxlen = maxlen
        self.drops = 0
        self._q: deque[Snapshot] = deque()

    def put(self, snap: Snapshot) -> None:
        """Called by the loop thread only."""
        if len(self._q) >= self.maxlen:
            self.drops += 1
        else:
            self._q.append(snap)

    def drain(self) -> list[Snapshot]:
        """Every queued snapshot, oldest first (consumer side)."""
        out = []
        q = self._q
        while q:
            out.append(q.popleft())
        return out

    def __len__(self) -> int:
        return len(self._q)


class Subscriptions:
    """Who gets every snapshot: ``subscribe``/``unsubscribe`` from any thread (the list is replaced, never
    changed in place), ``put`` from the one thread that produces the snapshots."""

    def __init__(self) -> None:
        self._subs: list[Subscription] = []

    def subscribe(self, maxlen: int) -> Subscription:
        """A queue that receives every snapshot from now on (drops counted if it overflows)."""
        sub = Subscription(maxlen)
        self._subs = [*self._subs, sub]
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        self._subs = [s for s in self._subs if s is not sub]

    def put(self, snap: Snapshot) -> None:
        for sub in self._subs:
            sub.put(snap)
