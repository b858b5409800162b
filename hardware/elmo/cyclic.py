"""The cyclic exchange with the drives: RPDO1 (controlword + set-point) to every drive, then SYNC; the
drives answer each SYNC with TPDO1 (statusword, position actual, current actual) and TPDO3 (velocity actual).

``Exchange.wait_answers()`` waits (one period; 50 ms unpaced) for the answers to the last SYNC,
``pace()`` keeps SYNCs one period apart on a real bus, ``send(controlwords, setpoints)`` puts one RPDO1 per
drive and the SYNC on the bus. The TPDO callbacks run in canopen's notifier thread and only store numbers.
The SYNC count is the drives' sample clock (``t_s`` = count x period). Nothing here blocks on SDO.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable, Sequence

from hardware.elmo import objects as ob
from hardware.elmo.link import Network

TPDO1 = struct.Struct("<Hih")  # statusword, position actual, current actual
TPDO3 = struct.Struct("<i")  # velocity actual
RPDO1 = struct.Struct("<Hi")  # controlword, set-point
#: On the in-process virtual bus (emulated drives in threads of this process) wait up to this long for the
#: answers of a SYNC, so a GIL-starved emulator thread is not "stale"; on a real bus one period.
VIRTUAL_ANSWER_WAIT_S = 0.05


class Exchange:
    """Latest TPDO data per drive and the sending side of the cycle (one thread sends: the loop's)."""

    def __init__(
        self, network: Network, node_ids: tuple[int, ...], period_s: float, pace: bool, answer_wait_s: float
    ) -> None:
        n = len(node_ids)
        self.network = network
        self.node_ids = node_ids
        self.period_s = period_s
        self.pace_on = pace
        self.sw = [0] * n
        self.pos = [0] * n
        self.cur = [0] * n
        self.vel = [0] * n  # counts/s
        self.seen = [0] * n  # SYNC count when the drive's TPDO1 last arrived
        self.vel_seen = [0] * n  # and its TPDO3
        self.sync_count = 0
        self._rx_mask = 0  # bit i: TPDO1 of drive i; bit n + i: its TPDO3
        self._all_mask = (1 << 2 * n) - 1
        self._rx_event = threading.Event()
        self._last_sync = 0.0
        self._answer_wait_s = answer_wait_s

    def subscribe(self) -> None:
        for i, nid in enumerate(self.node_ids):
            self.network.subscribe(ob.TPDO1_BASE + nid, self._tpdo1_cb(i))
            self.network.subscribe(ob.TPDO3_BASE + nid, self._tpdo3_cb(i))

    @property
    def answered(self) -> bool:
        return self._rx_mask == self._all_mask

    def missing(self) -> list[tuple[int, str]]:
        """(drive index, 'TPDO1' or 'TPDO3') of every answer to the last SYNC not received."""
        n = len(self.node_ids)
        return [
            (i, "TPDO1" if not self._rx_mask >> i & 1 else "TPDO3")
            for i in range(n)
            if not (self._rx_mask >> i & 1 and self._rx_mask >> (n + i) & 1)
        ]

    def wait_answers(self, short: bool = False, timeout_s: float | None = None) -> bool:
        """Wait for every TPDO answering the last SYNC (one period when ``short``); True when all came."""
        if self._rx_mask != self._all_mask:
            wait = timeout_s if timeout_s is not None else self.period_s if short else self._answer_wait_s
            self._rx_event.wait(wait)
        return self._rx_mask == self._all_mask

    def pace(self) -> None:
        """On a real bus, sleep until one period after the last SYNC."""
        if self.pace_on:
            wait = self._last_sync + self.period_s - time.monotonic()
            if wait > 0.0:
                time.sleep(wait)

    def send(self, controlwords: Sequence[int], setpoints: Sequence[int]) -> None:
        """One RPDO1 per drive, then SYNC (``can.CanError`` propagates: the caller faults)."""
        send = self.network.send_message
        for nid, cw, sp in zip(self.node_ids, controlwords, setpoints, strict=True):
            send(ob.RPDO1_BASE + nid, RPDO1.pack(cw, sp))
        self._rx_mask = 0
        self._rx_event.clear()
        self.sync_count += 1
        self._last_sync = time.monotonic()
        send(ob.SYNC_COB, b"")

    def send_rpdo(self, i: int, controlword: int, setpoint: int) -> None:
        """One RPDO1 outside the cycle (stop, quick stop on EMCY, close: acts at once, asynchronous)."""
        self.network.send_message(ob.RPDO1_BASE + self.node_ids[i], RPDO1.pack(controlword, setpoint))

    def release(self) -> None:
        """Wake any waiter (close)."""
        self._rx_event.set()

    def refresh_seen(self) -> None:
        """Missing TPDOs count again from now (after a reset): a drive still silent is stale 2 SYNCs later."""
        floor = self.sync_count - 1
        self.seen = [max(s, floor) for s in self.seen]
        self.vel_seen = [max(s, floor) for s in self.vel_seen]

    # --- notifier-thread callbacks: short ----------------------------------------------------------

    def _tpdo1_cb(self, i: int) -> Callable[[int, bytearray, float], None]:
        bit = 1 << i

        def on_tpdo1(can_id: int, data: bytearray, ts: float) -> None:
            if len(data) != TPDO1.size:
                return
            self.sw[i], self.pos[i], self.cur[i] = TPDO1.unpack(data)
            self.seen[i] = self.sync_count
            self._rx_mask |= bit
            if self._rx_mask == self._all_mask:
                self._rx_event.set()

        return on_tpdo1

    def _tpdo3_cb(self, i: int) -> Callable[[int, bytearray, float], None]:
        bit = 1 << (len(self.node_ids) + i)

        def on_tpdo3(can_id: int, data: bytearray, ts: float) -> None:
            if len(data) != TPDO3.size:
                return
            (self.vel[i],) = TPDO3.unpack(data)
            self.vel_seen[i] = self.sync_count
            self._rx_mask |= bit
            if self._rx_mask == self._all_mask:
                self._rx_event.set()

        return on_tpdo3
