"""Whether each browser still gets the page, on two levels, and what the page does when one does not.

The network: per browser, a watch on viser's event loop sends a WebSocket ping every PROBE_PERIOD_S. A ping
is queued behind everything already sent on that socket, and the browser's network stack answers it once it
has received all of that, so a pong proves delivery. A browser that answered no ping for STALL_S (its socket
does not drain: a stalled network, a frozen browser) is one the page has not delivered to for that long:
``on_stalled(client_id, silent_s)`` is called once and the watch ends; the page gives back its lease and closes
the connection (``close_client``) so that the browser reconnects and gets the whole page again.

The page script: per browser, a thread asks the page a question through viser's own path
(``client.local_storage.get_item``: queued behind everything sent to that browser, answered by its script once
it has handled all of it). A browser whose script is behind (a slow software renderer on a loaded machine:
answers took up to 10 s at load 14 here while pings took 34 ms) would queue what it is sent and show it ever
later, so while its question has waited BEHIND_S the page sends it no plot data (``behind``), and from STALL_S
(with its pings answered: the network is fine) ``on_behind(client_id, silent_s)`` is called once per episode.
When it answers, the next pass sends it the current window: it is resynchronised, and its strip says meanwhile
how old it is (``web.strip``'s overlay runs in the browser).

viser 1.1 has no public call for one client's socket: the ping watch and ``close_client`` use the table that
``ViserServer.disconnect_all_clients`` uses (``_websock_server._live_connections``).
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import viser

#: A browser that answered nothing for this long is stalled [s].
STALL_S = 1.0
#: A browser whose page script has not answered for this long gets no plot data until it does [s].
BEHIND_S = 0.5
#: How often each browser is pinged, and asked again after an answer [s].
PROBE_PERIOD_S = 0.25
PROBE_KEY = "wpconsole-delivery-probe"
#: How long closing a stalled browser's socket may wait for its closing handshake before dropping it [s].
CLOSE_TIMEOUT_S = 0.5
Stalled = Callable[[int, float], None]


def _socket(server: viser.ViserServer, client_id: int) -> tuple[Any, asyncio.AbstractEventLoop | None]:
    ws = server._websock_server
    return ws._live_connections.get(client_id), ws._background_event_loop


def close_client(server: viser.ViserServer, client_id: int, reason: str) -> bool:
    """Close one browser's websocket (it reconnects, and viser sends it the whole page); whether it was open."""
    conn, loop = _socket(server, client_id)
    if conn is None or loop is None:
        return False
    conn.close_timeout = CLOSE_TIMEOUT_S
    asyncio.run_coroutine_threadsafe(conn.close(1011, reason[:120]), loop)
    return True


class DeliveryWatch:
    """The two watches of one page's browsers. ``watch`` a browser on connect, ``forget`` it on disconnect."""

    def __init__(self, server: viser.ViserServer, on_stalled: Stalled, on_behind: Stalled, stall_s: float = STALL_S):
        self.server = server
        self.on_stalled = on_stalled
        self.on_behind = on_behind
        self.stall_s = stall_s
        self._tasks: dict[int, Future[None]] = {}
        self._stops: dict[int, threading.Event] = {}
        #: Per browser: the round trip of its newest pong [s]; when it last answered a ping [s, monotonic].
        self.round_trip_s: dict[int, float] = {}
        self._ponged: dict[int, float] = {}
        #: Per browser whose page script owes an answer: when the question was asked [s, monotonic].
        self._asked: dict[int, float] = {}
        self._lock = threading.Lock()

    def watch(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        conn, loop = _socket(self.server, cid)
        stop = threading.Event()
        with self._lock:
            self._stops[cid] = stop
            if conn is not None and loop is not None:
                self._tasks[cid] = asyncio.run_coroutine_threadsafe(self._pings(cid, conn), loop)
        threading.Thread(target=self._questions, args=(client, stop), name=f"page-probe-{cid}", daemon=True).start()

    def forget(self, client_id: int) -> None:
        with self._lock:
            task, stop = self._tasks.pop(client_id, None), self._stops.pop(client_id, None)
            for table in (self.round_trip_s, self._ponged, self._asked):
                table.pop(client_id, None)
        if task is not None:
            task.cancel()
        if stop is not None:
            stop.set()

    def stop(self) -> None:
        with self._lock:
            ids = list(self._stops)
        for cid in ids:
            self.forget(cid)

    def behind(self, client_id: int, now: float) -> bool:
        """Whether the page script of ``client_id`` has owed an answer for BEHIND_S at ``now`` [s, monotonic]."""
        asked = self._asked.get(client_id)
        return asked is not None and now - asked >= BEHIND_S

    # --- the network: pings --------------------------------------------------------------------------
    async def _pong(self, conn: Any) -> None:
        waiter = await conn.ping()  # waits while the socket's buffer does not drain: inside the time limit too
        await waiter

    async def _pings(self, client_id: int, conn: Any) -> None:
        last = time.monotonic()  # when the newest answered ping was sent (the watch starts with the connection)
        while True:
            sent = time.monotonic()
            try:
                await asyncio.wait_for(self._pong(conn), timeout=max(0.05, last + self.stall_s - sent))
            except TimeoutError:
                silent = time.monotonic() - last
                threading.Thread(target=self.on_stalled, args=(client_id, silent), name="page-stalled").start()
                return
            except Exception:  # closed (the disconnect callback forgets this browser)
                return
            last = now = time.monotonic()
            with self._lock:
                self.round_trip_s[client_id], self._ponged[client_id] = now - sent, now
            await asyncio.sleep(PROBE_PERIOD_S)

    # --- the page script: questions ------------------------------------------------------------------
    def _questions(self, client: viser.ClientHandle, stop: threading.Event) -> None:
        cid = client.client_id
        while not stop.is_set():
            asked = time.monotonic()
            with self._lock:
                self._asked[cid] = asked
            told = False
            while not stop.is_set():
                try:
                    client.local_storage.get_item(PROBE_KEY, timeout=self.stall_s if not told else 1.0)
                    break
                except TimeoutError:
                    told = told or self._tell_behind(cid, asked)
                except RuntimeError as e:  # gone, or an answer saying the browser blocks localStorage (answered)
                    if "disconnected" in str(e):
                        return
                    break
            with self._lock:
                self._asked.pop(cid, None)
            stop.wait(PROBE_PERIOD_S)

    def _tell_behind(self, cid: int, asked: float) -> bool:
        """``on_behind`` once the script has owed an answer for STALL_S while the network delivers (pings answered
        within BEHIND_S; otherwise the ping watch decides); whether it was told."""
        now = time.monotonic()
        ponged = self._ponged.get(cid)
        if now - asked < self.stall_s or ponged is None or now - ponged > BEHIND_S:
            return False
        self.on_behind(cid, now - asked)
        return True
