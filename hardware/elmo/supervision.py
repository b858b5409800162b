"""Supervision of the drives and the bus: latched faults, each naming the node and the object.

Fault keys are ``code:node`` (or ``code`` for the whole bus); each fault stops the arm (the driver
quick-stops all drives) except ``enable_timeout`` (the driver disables all). Codes:
``emcy`` (EMCY frame; 0x603F / 0x2081 sub5 read afterwards in a worker and added to the message),
``heartbeat_lost`` (no heartbeat for 3 producer periods), ``nmt_state`` (a node left operational),
``reboot`` (a boot-up frame after start-up: the drive lost power or reset; it is re-configured on reset),
``drive_fault`` (statusword in FAULT without EMCY), ``stale_data`` (TPDO1 or TPDO3 missing for 2 SYNC
cycles), ``bus_error`` (an error frame, or a send failing), ``enable_timeout``, ``reset_failed``.

The callbacks run in canopen's notifier thread: they only record and call ``on_fault``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can
import canopen

from hardware.base import ArmError, Fault
from hardware.elmo import cia402
from hardware.elmo import objects as ob
from hardware.elmo.cia402 import State
from hardware.elmo.cyclic import Exchange
from hardware.elmo.link import SdoAccess

#: Faults after which the drives are disabled rather than quick-stopped.
DISABLING_CODES = ("enable_timeout",)


class FaultBook:
    """Latched faults by key; ``t_s`` on the SYNC clock. Thread-safe (notifier thread and tick thread)."""

    def __init__(self, clock_s: Callable[[], float]) -> None:
        self._clock_s = clock_s
        self._faults: dict[str, Fault] = {}
        self._lock = threading.Lock()
        self.snapshot: tuple[Fault, ...] = ()

    def add(self, key: str, message: str) -> bool:
        """Latch a fault; False when that key is latched already."""
        with self._lock:
            if key in self._faults:
                return False
            self._faults[key] = Fault(key.split(":")[0], message, self._clock_s(), "arm")
            self.snapshot = tuple(self._faults.values())
        return True

    def extend_message(self, key: str, extra: str) -> None:
        with self._lock:
            old = self._faults.get(key)
            if old is not None:
                self._faults[key] = Fault(old.code, old.message + extra, old.t_s, old.source)
                self.snapshot = tuple(self._faults.values())

    def clear(self) -> None:
        with self._lock:
            self._faults.clear()
            self.snapshot = ()

    def has(self, key: str) -> bool:
        return key in self._faults

    def names_node(self, nid: int) -> bool:
        return any(k.endswith(f":{nid}") for k in self._faults)

    def __bool__(self) -> bool:
        return bool(self._faults)


class Supervisor:
    """Heartbeats, NMT states, boot-ups, EMCY and error frames; ``check()`` once per tick (cheap)."""

    def __init__(
        self,
        x: Exchange,
        names: tuple[str, ...],
        heartbeat_ms: int,
        on_fault: Callable[[str, str], None],
    ) -> None:
        n = len(x.node_ids)
        self.x = x
        self.names = names
        self.heartbeat_ms = heartbeat_ms
        self.on_fault = on_fault
        self.hb_time = [time.monotonic()] * n
        self.hb_state = [-1] * n
        self.hb_operational = [False] * n
        self.booted = [threading.Event() for _ in range(n)]
        #: Drives that sent a boot-up after start-up and are not re-configured yet.
        self.rebooted: set[int] = set()
        #: Drives being re-configured: their silence and NMT state are expected.
        self.configuring: set[int] = set()
        self.started = False
        self.on_emcy: Callable[[int, str], None] | None = None

    def attach(self, i: int, node: canopen.RemoteNode) -> None:
        node.nmt.add_heartbeat_callback(self._heartbeat_cb(i))
        node.emcy.add_callback(self._emcy_cb(i))

    def restart_clock(self, i: int | None = None) -> None:
        """Heartbeats count from now (start-up, re-configuration)."""
        now = time.monotonic()
        for k in range(len(self.hb_time)) if i is None else (i,):
            self.hb_time[k] = now

    def check(self, faults: FaultBook) -> None:
        """Per tick: heartbeats, stale TPDOs, drives reporting FAULT."""
        x = self.x
        now = time.monotonic()
        limit = 3 * self.heartbeat_ms / 1000.0
        for i, nid in enumerate(x.node_ids):
            if i in self.configuring or i in self.rebooted:
                continue
            silent = now - self.hb_time[i]
            if silent > limit and not faults.has(f"heartbeat_lost:{nid}"):
                self.on_fault(
                    f"heartbeat_lost:{nid}",
                    f"{self.names[i]}: heartbeat 0x{ob.HEARTBEAT_BASE + nid:03X} (producer 0x1017 = "
                    f"{self.heartbeat_ms} ms) not received for {1000 * silent:.0f} ms (> 3 periods)",
                )
            missed = x.sync_count - x.seen[i]
            missed_vel = x.sync_count - x.vel_seen[i]
            if x.sync_count > 0 and max(missed, missed_vel) >= 2 and not faults.has(f"stale_data:{nid}"):
                what = (
                    f"TPDO1 0x{ob.TPDO1_BASE + nid:03X} (statusword 0x6041, position 0x6064, current 0x6078)"
                    if missed >= 2
                    else f"TPDO3 0x{ob.TPDO3_BASE + nid:03X} (velocity 0x606C)"
                )
                self.on_fault(
                    f"stale_data:{nid}",
                    f"{self.names[i]}: {what} missing for {max(missed, missed_vel)} SYNC cycles: data stale",
                )
            if cia402.decode(x.sw[i]) is State.FAULT and not faults.names_node(nid):
                self.on_fault(f"drive_fault:{nid}", f"{self.names[i]}: statusword 0x{x.sw[i]:04X} reports FAULT")

    # --- notifier-thread callbacks: short ---------------------------------------------------------

    def _heartbeat_cb(self, i: int) -> Callable[[int], None]:
        nid = self.x.node_ids[i]

        def on_heartbeat(state: int) -> None:
            self.hb_time[i] = time.monotonic()
            self.hb_state[i] = state
            if state == ob.NMT_BOOT_UP_STATE:
                self.booted[i].set()
            if not self.started:
                return
            if state == ob.NMT_BOOT_UP_STATE:
                self.hb_operational[i] = False
                self.rebooted.add(i)
                self.on_fault(
                    f"reboot:{nid}",
                    f"{self.names[i]}: boot-up frame 0x{ob.HEARTBEAT_BASE + nid:03X}: the drive rebooted (power cut, "
                    "e.g. an e-stop?) and lost its configuration; reset re-configures it, then enable",
                )
            elif state == ob.NMT_OPERATIONAL_STATE:
                self.hb_operational[i] = True
            elif self.hb_operational[i] and i not in self.configuring:
                # A heartbeat still in flight from before NMT start is no fault: only leaving operational is.
                name = ob.NMT_STATE_NAMES.get(state, str(state))
                self.on_fault(
                    f"nmt_state:{nid}",
                    f"{self.names[i]}: NMT state {name} (heartbeat 0x{ob.HEARTBEAT_BASE + nid:03X}), not operational",
                )

        return on_heartbeat

    def _emcy_cb(self, i: int) -> Callable[[canopen.emcy.EmcyError], None]:
        nid = self.x.node_ids[i]

        def on_emcy(err: canopen.emcy.EmcyError) -> None:
            if err.code & 0xFF00 == 0 or not self.started:
                return
            key = f"emcy:{nid}"
            self.on_fault(
                key,
                f"{self.names[i]}: EMCY 0x{ob.EMCY_BASE + nid:03X} error code 0x{err.code:04X} "
                f"({ob.emcy_text(err.code)}), error register 0x{err.register:02X}",
            )
            if self.on_emcy is not None:
                self.on_emcy(i, key)

        return on_emcy

    def explain_emcy(self, sdo: SdoAccess, faults: FaultBook, i: int, key: str) -> None:
        """Worker thread: read 0x603F and 0x2081 sub5 of drive ``i`` and add them to its EMCY fault message."""
        try:
            code = sdo.read(i, ob.ERROR_CODE, 0, "<H")
            reason = sdo.read(i, ob.ELMO_EXTENDED_ERROR, 5, "<I")
            extra = (
                f"; 0x603F error code = 0x{code:04X} ({ob.emcy_text(code)});"
                f" 0x2081 sub5 motor fault reason = 0x{reason:08X}"
            )
        except ArmError as exc:
            extra = f"; error details unreadable ({exc})"
        faults.extend_message(key, extra)

    def on_error_frame(self, msg: can.Message, channel: object) -> None:
        cls = msg.arbitration_id
        what = "bus-off" if cls & 0x40 else "controller problem" if cls & 0x04 else "bus error"
        self.on_fault("bus_error", f"CAN {what} (error frame, class 0x{cls:03X}) on channel {channel}")
