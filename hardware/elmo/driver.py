"""``ElmoArm``: Elmo (SimplIQ Whistle) CiA 402 drives on a CAN bus behind ``hardware.Arm``.

Start-up (``open_elmo_arm``), per node unless stated: NMT reset communication, wait for the boot-up
frame; SDO reads of identity 0x1018, supported modes 0x6502, rated current 0x6075 and position actual
0x6064; mode: interpolated position (7) when 0x6502 offers it (0x60C2 = SYNC period in ms), else profile
position (1), confirmed by reading 0x6061; TPDO1 = statusword 0x6041 + position actual 0x6064 + current actual
0x6078 and TPDO3 = velocity actual 0x606C, on every SYNC (transmission type 1); RPDO1 = controlword 0x6040 +
set-point (0x60C1 sub1 in IP, 0x607A in PP), asynchronous (255) so a controlword acts at once; producer
heartbeat 0x1017 and consumer heartbeat 0x1016 (the console's own heartbeat 0x700 + 127, sent by this driver);
NMT start; one SYNC to read the first sample. Any SDO abort/timeout fails start-up with ``ArmError`` naming
node and object; nothing is left enabled (no drive is ever enabled during start-up) and the nodes are put back
to pre-operational.

Tick (``command``): waits (one period; 50 ms unpaced) for the answers to the previous SYNC, paces to the SYNC
period on a real bus, then one RPDO1 per drive (controlword from the drive's last statusword and the goal,
``cia402.next_controlword``), then SYNC. ``read`` waits likewise for the TPDOs answering the last SYNC and
converts them (``JointUnits``). Time ``t_s`` is SYNC count x period (the drives' sample clock); ``dq_rad_s``
is the drives' velocity actual 0x606C (TPDO3), the velocity at the sample instant: the momentum observer of
the current-based force needs it (a difference of 4 ms position samples lags by half a period and let the
drives' tracking torque leak into the force, measured unstable).

Faults (latched, each stops: all drives get quick stop; ``reset()`` clears them when the cause is gone;
``reset()`` never enables): ``emcy`` (EMCY frame; 0x603F / 0x2081 sub5 read afterwards in a worker and
added to the message), ``heartbeat_lost`` (no heartbeat for 3 producer periods), ``nmt_state`` (a node
left operational), ``drive_fault`` (statusword in FAULT without EMCY), ``stale_data`` (TPDO1 or TPDO3
missing for 2 SYNC cycles), ``bus_error`` (an error frame, or a send failing).

Wrench: a real bus carries no F/T sensor (``wrench`` None). ``wrench_source`` (used by can-sim only)
is a simulated-sensor side channel: a callable returning the simulated wrist wrench of the last SYNC.
"""

from __future__ import annotations

import contextlib
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen
import numpy as np
from canopen.sdo.exceptions import SdoError

from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription, JointSpec, workpartner_description
from hardware.elmo import cia402
from hardware.elmo import objects as ob
from hardware.elmo.cia402 import Goal, State
from hardware.elmo.units import JointUnits

_TPDO = struct.Struct("<Hih")  # statusword, position actual, current actual
_VELOCITY = struct.Struct("<i")  # TPDO3: velocity actual
_RPDO = struct.Struct("<Hi")  # controlword, set-point
_STATE_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class DriveInfo:
    """What start-up read from one drive."""

    node_id: int
    joint: str
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    supported_modes: int
    rated_current_ma: int
    mode: int


class _ErrorFrames(can.Listener):
    """Reports CAN error frames to the arm (python-can delivers them where the interface does)."""

    def __init__(self, arm: ElmoArm) -> None:
        self.arm = arm

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.arm._on_error_frame(msg)


class _LockedLogger(can.Listener):
    """A python-can Logger fed from the notifier (received frames) and the sending thread (sent frames)."""

    def __init__(self, path: str) -> None:
        self._log = can.Logger(path)
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._log.on_message_received(msg)

    def stop(self) -> None:
        with self._lock:
            self._log.stop()


class _Network(canopen.Network):
    """canopen Network whose sent frames also go to the log (when logging)."""

    tx_log: _LockedLogger | None = None

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        if self.tx_log is not None:
            msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False, is_rx=False)
            msg.timestamp = time.time()
            self.tx_log.on_message_received(msg)


class ElmoArm:
    """Elmo drives on CAN as a ``hardware.Arm``. Build with ``open_elmo_arm`` (or ``open_can_sim``).

    Call ``read``/``command`` from one thread (the loop); ``enable``/``disable``/``stop``/``reset`` from
    the same thread between ticks.
    """

    def __init__(
        self,
        desc: ArmDescription,
        network: _Network,
        node_ids: tuple[int, ...],
        sync_rate_hz: float,
        *,
        heartbeat_ms: int,
        master_heartbeat_ms: int,
        sdo_timeout_s: float,
        boot_timeout_s: float,
        wrench_source: Callable[[], np.ndarray | None] | None = None,
        on_close: Callable[[], None] | None = None,
        pace: bool = True,
    ) -> None:
        self._desc = desc
        self.network = network
        self.node_ids = node_ids
        self.period_s = 1.0 / sync_rate_hz
        self.heartbeat_ms = heartbeat_ms
        self.master_heartbeat_ms = master_heartbeat_ms
        self.sdo_timeout_s = sdo_timeout_s
        self.boot_timeout_s = boot_timeout_s
        self._wrench_source = wrench_source
        self._on_close = on_close
        n = len(node_ids)
        self.units = [JointUnits.from_joint(j) for j in desc.joints]
        self.drive_info: tuple[DriveInfo, ...] = ()
        self.mode = cia402.MODE_INTERPOLATED_POSITION
        self._nodes: list[canopen.RemoteNode] = []
        self._index = {nid: i for i, nid in enumerate(node_ids)}
        # Latest TPDO1 data (written by the notifier thread).
        self._sw = [0] * n
        self._pos = [0] * n
        self._cur = [0] * n
        self._vel = [0] * n  # TPDO3: velocity actual [counts/s]
        self._seen = [0] * n  # SYNC count when the node's TPDO1 last arrived
        self._vel_seen = [0] * n  # and its TPDO3
        self._rx_mask = 0  # bit i: TPDO1 of node i; bit n + i: its TPDO3
        self._all_mask = (1 << 2 * n) - 1
        self._rx_event = threading.Event()
        self._hb_time = [time.monotonic()] * n
        self._hb_state = [-1] * n
        self._hb_operational = [False] * n
        self._booted = [threading.Event() for _ in node_ids]
        self._sync_count = 0
        self._hold = [0] * n
        self._goal = Goal.DISABLED
        self._stopped = False
        self._reset_edge = [False] * n
        self._faults: dict[str, Fault] = {}
        self._fault_lock = threading.Lock()
        self._sdo_lock = threading.Lock()
        self._master_hb: canopen.network.PeriodicMessageTask | None = None
        self._started = False
        self._closed = False
        self._state: ArmState | None = None
        self._pace = pace
        # Real bus: wait at most one period for the TPDOs answering the last SYNC. Unpaced (virtual bus,
        # emulated drives = the clock): up to 50 ms, so a GIL-starved emulator thread is not "stale".
        self._answer_wait_s = self.period_s if pace else max(self.period_s, 0.05)
        self._last_sync = 0.0

    # --- hardware.Arm --------------------------------------------------------------------------------

    @property
    def description(self) -> ArmDescription:
        return self._desc

    def read(self) -> ArmState:
        """Latest drive data; waits at most one SYNC period for the TPDOs answering the last SYNC."""
        if not self._closed and self._started and self._rx_mask != self._all_mask:
            self._rx_event.wait(self.period_s if self._faults else self._answer_wait_s)
        self._supervise()
        sample = min(self._seen) if self._seen else 0
        q = np.array([u.counts_to_rad(c) for u, c in zip(self.units, self._pos, strict=True)])
        cur = np.array([u.permille_to_a(r) for u, r in zip(self.units, self._cur, strict=True)])
        dq = np.array([u.counts_s_to_rad_s(v) for u, v in zip(self.units, self._vel, strict=True)])
        wrench = self._wrench_source() if self._wrench_source is not None else None
        faults = tuple(self._faults.values())
        self._state = ArmState(
            t_s=sample * self.period_s,
            q_rad=frozen_array(q),
            dq_rad_s=frozen_array(dq),
            current_a=frozen_array(cur),
            wrench=None if wrench is None else frozen_array(wrench),
            enabled=self._is_enabled(),
            stopped=self._stopped,
            faults=faults,
        )
        return self._state

    def command(self, q_rad: np.ndarray) -> None:
        """Send RPDO1 (controlword + set-point) to every drive, then SYNC. Set-points are used only
        while enabled (clipped to the joint limits); otherwise each drive holds its actual position."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (len(self.node_ids),) or not np.all(np.isfinite(q)):
            raise ValueError(f"q_rad must be {len(self.node_ids)} finite joint positions [rad], got {q_rad!r}")
        if self._closed:
            return
        if self._rx_mask != self._all_mask:
            # The answers to the last SYNC (once faulted, silent drives cost one period, no more).
            self._rx_event.wait(self.period_s if self._faults else self._answer_wait_s)
        if self._pace:
            wait = self._last_sync + self.period_s - time.monotonic()
            if wait > 0.0:
                time.sleep(wait)
        self._supervise()
        following = self._is_enabled()
        try:
            for i, nid in enumerate(self.node_ids):
                state = cia402.decode(self._sw[i])
                if following:
                    j = self._desc.joints[i]
                    setpoint = self.units[i].rad_to_counts(min(max(q[i], j.q_min_rad), j.q_max_rad))
                else:
                    setpoint = self._pos[i] if state is not State.OPERATION_ENABLED else self._hold[i]
                self._hold[i] = setpoint
                self._send_rpdo(nid, self._controlword(i, state), setpoint)
            self._rx_mask = 0
            self._rx_event.clear()
            self._sync_count += 1
            self._last_sync = time.monotonic()
            self.network.send_message(ob.SYNC_COB, b"")
        except can.CanError as exc:
            self._add_fault("bus_error", f"CAN send failed on the bus ({exc}): drives not commanded")

    def enable(self) -> None:
        """Walk every drive to OPERATION ENABLED, holding its actual position; ArmError when stopped,
        faulted, or a drive does not get there within 1 s (then all drives are disabled again)."""
        if self._closed:
            raise ArmError("enable refused: the CAN arm is closed")
        if self._stopped:
            raise ArmError("enable refused: stop latched (reset first)")
        if self._faults:
            f = next(iter(self._faults.values()))
            raise ArmError(f"enable refused: faulted ({f.code}: {f.message})")
        self._hold = list(self._pos)
        self._goal = Goal.ENABLED
        try:
            self._walk(lambda s: s is State.OPERATION_ENABLED, "operation enabled")
        except ArmError:
            self.disable()
            raise

    def disable(self) -> None:
        """Disable operation (drives switched on, drive function off: brakes / gears hold)."""
        self._goal = Goal.DISABLED
        self._send_now()

    def stop(self) -> None:
        """Quick stop on every drive, latched until ``reset()``."""
        self._stopped = True
        self._goal = Goal.QUICK_STOP
        self._send_now()

    def reset(self) -> None:
        """Fault reset (rising edge of controlword bit 7) on drives in FAULT, quick-stopped drives to
        switch-on disabled, then clear the stop latch and every fault whose cause is gone. Never enables."""
        if self._closed:
            return
        try:
            for i, nid in enumerate(self.node_ids):
                state = cia402.decode(self._read_statusword(i))
                if state in (State.FAULT, State.FAULT_REACTION):
                    self._send_rpdo(nid, cia402.CW_DISABLE_VOLTAGE, self._pos[i])
                    self._send_rpdo(nid, cia402.CW_FAULT_RESET, self._pos[i])
                    self._send_rpdo(nid, cia402.CW_DISABLE_VOLTAGE, self._pos[i])
                elif state is State.QUICK_STOP_ACTIVE:
                    self._send_rpdo(nid, cia402.CW_DISABLE_VOLTAGE, self._pos[i])
        except (ArmError, can.CanError) as exc:
            self._add_fault("reset_failed", f"reset could not reach the drives: {exc}")
            return
        self._goal = Goal.DISABLED
        self._stopped = False
        with self._fault_lock:
            self._faults.clear()
        # Missing TPDOs count again from here: a drive still silent is stale 2 SYNCs later.
        self._seen = [max(s, self._sync_count - 1) for s in self._seen]
        self._vel_seen = [max(s, self._sync_count - 1) for s in self._vel_seen]
        try:
            states = [cia402.decode(self._read_statusword(i)) for i in range(len(self.node_ids))]
        except ArmError as exc:
            self._add_fault("reset_failed", str(exc))
            return
        for i, s in enumerate(states):
            if s in (State.FAULT, State.FAULT_REACTION):
                self._add_fault(f"drive_fault:{self.node_ids[i]}", self._name(i) + ": still in FAULT after reset")
        self._supervise()

    def close(self) -> None:
        """Disable the drives, stop the master heartbeat, NMT pre-operational, release the bus. Idempotent."""
        if self._closed:
            return
        if self._started:
            self._goal = Goal.DISABLED
            try:
                for i, nid in enumerate(self.node_ids):
                    self._send_rpdo(nid, cia402.CW_SHUTDOWN, self._pos[i])
            except (can.CanError, RuntimeError):
                pass
            self._release_nodes()
        self._closed = True
        self._shutdown()

    def _release_nodes(self) -> None:
        """NMT pre-operational to every node, best effort (the bus may already be gone)."""
        try:
            for nid in self.node_ids:
                self.network.send_message(ob.NMT_COB, bytes([ob.NMT_PRE_OPERATIONAL, nid]))
        except (can.CanError, RuntimeError):
            pass

    # --- start-up ------------------------------------------------------------------------------------

    def start(self) -> None:
        """The start-up sequence of the module docstring; ArmError (and the bus released) on failure."""
        try:
            self._start()
        except Exception as exc:
            self._release_nodes()
            self._closed = True
            self._shutdown()
            if isinstance(exc, ArmError):
                raise
            raise ArmError(f"CAN start-up failed: {exc}") from exc

    def _start(self) -> None:
        net = self.network
        od = ob.eds_path()
        for i, nid in enumerate(self.node_ids):
            node = canopen.RemoteNode(nid, canopen.import_od(od, nid))
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
            net.add_node(node)
            node.nmt.add_heartbeat_callback(self._heartbeat_cb(i))
            node.emcy.add_callback(self._emcy_cb(i))
            net.subscribe(ob.TPDO1_BASE + nid, self._tpdo_cb(i))
            net.subscribe(ob.TPDO3_BASE + nid, self._velocity_cb(i))
            self._nodes.append(node)
        for nid in self.node_ids:
            net.send_message(ob.NMT_COB, bytes([ob.NMT_RESET_COMMUNICATION, nid]))
        for i, ev in enumerate(self._booted):
            if not ev.wait(self.boot_timeout_s):
                raise ArmError(
                    f"{self._name(i)}: no boot-up frame (0x{ob.HEARTBEAT_BASE + self.node_ids[i]:03X}) within "
                    f"{self.boot_timeout_s:.1f} s after NMT reset communication"
                )
        period_ms = max(1, min(255, round(self.period_s * 1000.0)))
        self._master_hb = net.send_periodic(
            ob.HEARTBEAT_BASE + ob.MASTER_NODE_ID, bytes([5]), self.master_heartbeat_ms / 1000.0
        )
        infos = []
        for i, nid in enumerate(self.node_ids):
            ident = [self._sdo_u(i, ob.IDENTITY, s, "<I") for s in (1, 2, 3, 4)]
            modes = self._sdo_u(i, ob.SUPPORTED_MODES, 0, "<I")
            rated = self._sdo_u(i, ob.RATED_CURRENT, 0, "<I")
            if rated <= 0:
                raise ArmError(f"{self._name(i)}: motor rated current 0x6075 reads {rated} mA")
            self.units[i] = JointUnits.from_joint(self._desc.joints[i], rated)
            self._pos[i] = self._sdo_u(i, ob.POSITION_ACTUAL, 0, "<i")
            self._hold[i] = self._pos[i]
            mode = cia402.MODE_INTERPOLATED_POSITION if modes >> 6 & 1 else cia402.MODE_PROFILE_POSITION
            if not modes & 1 and mode == cia402.MODE_PROFILE_POSITION:
                raise ArmError(
                    f"{self._name(i)}: supported modes 0x6502 = 0x{modes:08X} offer neither IP (7) nor PP (1)"
                )
            if mode == cia402.MODE_INTERPOLATED_POSITION:
                self._sdo_write(i, ob.IP_PERIOD, 1, struct.pack("<B", period_ms))
                self._sdo_write(i, ob.IP_PERIOD, 2, struct.pack("<b", -3))
            self._sdo_write(i, ob.MODES_OF_OPERATION, 0, struct.pack("<b", mode))
            self._confirm_mode(i, mode)
            setpoint = (ob.IP_DATA, 1) if mode == cia402.MODE_INTERPOLATED_POSITION else (ob.TARGET_POSITION, 0)
            self._map_pdo(
                i,
                ob.TPDO1_COMM,
                ob.TPDO1_MAP,
                ob.TPDO1_BASE + nid,
                1,
                [(ob.STATUSWORD, 0, 16), (ob.POSITION_ACTUAL, 0, 32), (ob.CURRENT_ACTUAL, 0, 16)],
            )
            self._map_pdo(i, ob.TPDO3_COMM, ob.TPDO3_MAP, ob.TPDO3_BASE + nid, 1, [(ob.VELOCITY_ACTUAL, 0, 32)])
            self._map_pdo(
                i, ob.RPDO1_COMM, ob.RPDO1_MAP, ob.RPDO1_BASE + nid, 255, [(ob.CONTROLWORD, 0, 16), (*setpoint, 32)]
            )
            self._sdo_write(i, ob.PRODUCER_HEARTBEAT, 0, struct.pack("<H", self.heartbeat_ms))
            consumer = (ob.MASTER_NODE_ID << 16) | (3 * self.master_heartbeat_ms)
            self._sdo_write(i, ob.CONSUMER_HEARTBEAT, 1, struct.pack("<I", consumer))
            infos.append(
                DriveInfo(nid, self._desc.joints[i].name, ident[0], ident[1], ident[2], ident[3], modes, rated, mode)
            )
            self.mode = mode
        if len({d.mode for d in infos}) != 1:
            raise ArmError(
                "drives disagree on the operating mode: " + ", ".join(f"node {d.node_id}: {d.mode}" for d in infos)
            )
        self.drive_info = tuple(infos)
        now = time.monotonic()
        self._hb_time = [now] * len(self.node_ids)
        for nid in self.node_ids:
            net.send_message(ob.NMT_COB, bytes([ob.NMT_START, nid]))
        self._started = True
        for i, nid in enumerate(self.node_ids):
            self._send_rpdo(nid, cia402.next_controlword(State.SWITCH_ON_DISABLED, Goal.DISABLED), self._pos[i])
        self._rx_mask = 0
        self._rx_event.clear()
        self._sync_count += 1
        net.send_message(ob.SYNC_COB, b"")
        if not self._rx_event.wait(max(0.5, 20 * self.period_s)):
            n = len(self.node_ids)
            missing = [
                f"{self._name(i)} ({'TPDO1' if not self._rx_mask >> i & 1 else 'TPDO3'})"
                for i in range(n)
                if (self._rx_mask >> i & 1) == 0 or (self._rx_mask >> (n + i) & 1) == 0
            ]
            raise ArmError("no TPDO after NMT start and SYNC from " + ", ".join(missing))

    def _confirm_mode(self, i: int, mode: int) -> None:
        deadline = time.monotonic() + 0.5
        while True:
            shown = self._sdo_u(i, ob.MODES_DISPLAY, 0, "<b")
            if shown == mode:
                return
            if time.monotonic() > deadline:
                raise ArmError(f"{self._name(i)}: modes of operation display 0x6061 shows {shown}, wanted {mode}")
            time.sleep(0.01)

    def _map_pdo(
        self, i: int, comm: int, mapping: int, cob: int, trans: int, entries: list[tuple[int, int, int]]
    ) -> None:
        """CiA 301 PDO (re)mapping: invalidate, transmission type, clear map, entries, count, validate."""
        self._sdo_write(i, comm, 1, struct.pack("<I", cob | ob.COB_ID_INVALID))
        self._sdo_write(i, comm, 2, struct.pack("<B", trans))
        self._sdo_write(i, mapping, 0, b"\x00")
        for sub, (index, subindex, bits) in enumerate(entries, 1):
            self._sdo_write(i, mapping, sub, struct.pack("<I", index << 16 | subindex << 8 | bits))
        self._sdo_write(i, mapping, 0, struct.pack("<B", len(entries)))
        self._sdo_write(i, comm, 1, struct.pack("<I", cob))

    # --- SDO helpers (start-up, enable, reset; never in the tick) ------------------------------------------

    def _sdo_u(self, i: int, index: int, subindex: int, fmt: str) -> int:
        try:
            with self._sdo_lock:
                data = self._nodes[i].sdo.upload(index, subindex)
            return int(struct.unpack_from(fmt, data.ljust(struct.calcsize(fmt), b"\x00"))[0])
        except (SdoError, struct.error, can.CanError) as exc:
            raise ArmError(
                f"{self._name(i)}: SDO read of 0x{index:04X} sub{subindex} ({ob.object_name(index)}) failed: {exc}"
            ) from exc

    def _sdo_write(self, i: int, index: int, subindex: int, data: bytes) -> None:
        try:
            with self._sdo_lock:
                self._nodes[i].sdo.download(index, subindex, data)
        except (SdoError, can.CanError) as exc:
            raise ArmError(
                f"{self._name(i)}: SDO write of 0x{index:04X} sub{subindex} ({ob.object_name(index)}) failed: {exc}"
            ) from exc

    def _read_statusword(self, i: int) -> int:
        self._sw[i] = self._sdo_u(i, ob.STATUSWORD, 0, "<H")
        return self._sw[i]

    def _walk(self, done: Callable[[State], bool], what: str) -> None:
        """Send controlwords toward the goal, reading statuswords by SDO, until ``done`` for all drives."""
        deadline = time.monotonic() + _STATE_TIMEOUT_S
        while True:
            states = [cia402.decode(self._read_statusword(i)) for i in range(len(self.node_ids))]
            if all(done(s) for s in states):
                return
            if self._faults or time.monotonic() > deadline:
                bad = [f"{self._name(i)} in {s.value}" for i, s in enumerate(states) if not done(s)]
                raise ArmError(f"drives did not reach {what}: " + ", ".join(bad))
            for i, nid in enumerate(self.node_ids):
                if not done(states[i]):
                    self._send_rpdo(nid, self._controlword(i, states[i]), self._hold[i])

    def _send_now(self) -> None:
        if not self._started or self._closed:
            return
        try:
            for i, nid in enumerate(self.node_ids):
                self._send_rpdo(nid, self._controlword(i, cia402.decode(self._sw[i])), self._hold[i])
        except can.CanError as exc:
            self._add_fault("bus_error", f"CAN send failed on the bus ({exc})")

    # --- the tick's pieces ---------------------------------------------------------------------------

    def _controlword(self, i: int, state: State) -> int:
        goal = Goal.QUICK_STOP if self._stopped else self._goal
        if self._faults and goal is Goal.ENABLED:
            goal = Goal.QUICK_STOP
        cw = cia402.next_controlword(state, goal)
        if cw == cia402.CW_ENABLE_OPERATION:
            if self.mode == cia402.MODE_INTERPOLATED_POSITION:
                cw |= cia402.CW_BIT4
            else:
                cw |= cia402.CW_CHANGE_IMMEDIATELY
                if state is State.OPERATION_ENABLED and not self._sw[i] & cia402.SW_BIT12:
                    cw |= cia402.CW_BIT4
        return cw

    def _send_rpdo(self, nid: int, cw: int, setpoint: int) -> None:
        self.network.send_message(ob.RPDO1_BASE + nid, _RPDO.pack(cw, setpoint))

    def _is_enabled(self) -> bool:
        if self._goal is not Goal.ENABLED or self._stopped or self._faults or not self._started:
            return False
        return all(cia402.decode(sw) is State.OPERATION_ENABLED for sw in self._sw)

    def _supervise(self) -> None:
        """Cheap per-tick checks: heartbeats, stale TPDOs, drives reporting FAULT."""
        if not self._started or self._closed:
            return
        now = time.monotonic()
        limit = 3 * self.heartbeat_ms / 1000.0
        for i, nid in enumerate(self.node_ids):
            if now - self._hb_time[i] > limit and f"heartbeat_lost:{nid}" not in self._faults:
                self._add_fault(
                    f"heartbeat_lost:{nid}",
                    f"{self._name(i)}: heartbeat 0x{ob.HEARTBEAT_BASE + nid:03X} (producer 0x1017 = "
                    f"{self.heartbeat_ms} ms) not received for {1000 * (now - self._hb_time[i]):.0f} ms (> 3 periods)",
                )
            missed = self._sync_count - self._seen[i]
            missed_vel = self._sync_count - self._vel_seen[i]
            if self._sync_count > 0 and max(missed, missed_vel) >= 2 and f"stale_data:{nid}" not in self._faults:
                what = (
                    f"TPDO1 0x{ob.TPDO1_BASE + nid:03X} (statusword 0x6041, position 0x6064, current 0x6078)"
                    if missed >= 2
                    else f"TPDO3 0x{ob.TPDO3_BASE + nid:03X} (velocity 0x606C)"
                )
                self._add_fault(
                    f"stale_data:{nid}",
                    f"{self._name(i)}: {what} missing for {max(missed, missed_vel)} SYNC cycles: data stale",
                )
            if cia402.decode(self._sw[i]) is State.FAULT and not any(k.endswith(f":{nid}") for k in self._faults):
                self._add_fault(f"drive_fault:{nid}", f"{self._name(i)}: statusword 0x{self._sw[i]:04X} reports FAULT")

    def _add_fault(self, key: str, message: str) -> None:
        code = key.split(":")[0]
        with self._fault_lock:
            if key in self._faults:
                return
            self._faults[key] = Fault(code, message, self._sync_count * self.period_s, "arm")
        self._stopped = True

    def _replace_fault_message(self, key: str, message: str) -> None:
        with self._fault_lock:
            old = self._faults.get(key)
            if old is not None:
                self._faults[key] = Fault(old.code, message, old.t_s, old.source)

    def _name(self, i: int) -> str:
        return f"node {self.node_ids[i]} ({self._desc.joints[i].name})"

    # --- notifier-thread callbacks: short ------------------------------------------------------------

    def _tpdo_cb(self, i: int) -> Callable[[int, bytearray, float], None]:
        bit = 1 << i

        def on_tpdo(can_id: int, data: bytearray, ts: float) -> None:
            if len(data) != 8:
                return
            self._sw[i], self._pos[i], self._cur[i] = _TPDO.unpack(data)
            self._seen[i] = self._sync_count
            self._rx_mask |= bit
            if self._rx_mask == self._all_mask:
                self._rx_event.set()

        return on_tpdo

    def _velocity_cb(self, i: int) -> Callable[[int, bytearray, float], None]:
        bit = 1 << (len(self.node_ids) + i)

        def on_velocity(can_id: int, data: bytearray, ts: float) -> None:
            if len(data) != 4:
                return
            (self._vel[i],) = _VELOCITY.unpack(data)
            self._vel_seen[i] = self._sync_count
            self._rx_mask |= bit
            if self._rx_mask == self._all_mask:
                self._rx_event.set()

        return on_velocity

    def _heartbeat_cb(self, i: int) -> Callable[[int], None]:
        def on_heartbeat(state: int) -> None:
            self._hb_time[i] = time.monotonic()
            self._hb_state[i] = state
            if state == 0:
                self._booted[i].set()
            if state == 5:
                self._hb_operational[i] = True
            # A heartbeat still in flight from before NMT start is no fault: only leaving operational
            # (or a boot-up: the drive reset) after it was seen operational is.
            if self._started and not self._closed and state != 5 and (self._hb_operational[i] or state == 0):
                nid = self.node_ids[i]
                name = ob.NMT_STATE_NAMES.get(state, str(state))
                self._add_fault(
                    f"nmt_state:{nid}",
                    f"{self._name(i)}: NMT state {name} (heartbeat 0x{0x700 + nid:03X}), not operational",
                )

        return on_heartbeat

    def _emcy_cb(self, i: int) -> Callable[[canopen.emcy.EmcyError], None]:
        def on_emcy(err: canopen.emcy.EmcyError) -> None:
            if err.code & 0xFF00 == 0 or not self._started:
                return
            nid = self.node_ids[i]
            key = f"emcy:{nid}"
            self._add_fault(
                key,
                f"{self._name(i)}: EMCY 0x{ob.EMCY_BASE + nid:03X} error code 0x{err.code:04X} "
                f"({ob.emcy_text(err.code)}), error register 0x{err.register:02X}",
            )
            self._goal = Goal.QUICK_STOP
            try:
                for k, other in enumerate(self.node_ids):
                    self._send_rpdo(other, cia402.CW_QUICK_STOP, self._pos[k])
            except can.CanError:
                pass
            threading.Thread(target=self._explain_emcy, args=(i, key), daemon=True).start()

        return on_emcy

    def _explain_emcy(self, i: int, key: str) -> None:
        """Worker thread: read 0x603F and 0x2081 sub5 and add them to the EMCY fault message."""
        try:
            code = self._sdo_u(i, ob.ERROR_CODE, 0, "<H")
            reason = self._sdo_u(i, ob.ELMO_EXTENDED_ERROR, 5, "<I")
            extra = (
                f"; 0x603F error code = 0x{code:04X} ({ob.emcy_text(code)});"
                f" 0x2081 sub5 motor fault reason = 0x{reason:08X}"
            )
        except ArmError as exc:
            extra = f"; error details unreadable ({exc})"
        old = self._faults.get(key)
        if old is not None:
            self._replace_fault_message(key, old.message + extra)

    def _on_error_frame(self, msg: can.Message) -> None:
        cls = msg.arbitration_id
        what = "bus-off" if cls & 0x40 else "controller problem" if cls & 0x04 else "bus error"
        self._add_fault(
            "bus_error",
            f"CAN {what} (error frame, class 0x{cls:03X}) on channel {getattr(self.network.bus, 'channel_info', '?')}",
        )

    def _shutdown(self) -> None:
        if self._master_hb is not None:
            self._master_hb.stop()
            self._master_hb = None
        self._rx_event.set()
        with contextlib.suppress(Exception):
            self.network.disconnect()
        log = self.network.tx_log
        if log is not None:
            self.network.tx_log = None
            log.stop()
        if self._on_close is not None:
            cb, self._on_close = self._on_close, None
            cb()


def open_elmo_arm(
    interface: str,
    channel: str | int,
    bitrate: int = 1_000_000,
    node_ids: tuple[int, ...] = (1, 2, 3, 4, 5),
    joints: tuple[JointSpec, ...] | None = None,
    sync_rate_hz: float = 250.0,
    log_path: str | None = None,
    *,
    heartbeat_ms: int = 100,
    master_heartbeat_ms: int = 100,
    sdo_timeout_s: float = 0.3,
    boot_timeout_s: float = 2.0,
    wrench_source: Callable[[], np.ndarray | None] | None = None,
    on_close: Callable[[], None] | None = None,
    description: ArmDescription | None = None,
    pace: bool | None = None,
) -> ElmoArm:
    """Open Elmo drives on python-can ``interface``/``channel`` (kvaser, socketcan, pcan, virtual, ...)
    and run the start-up sequence; ``ArmError`` when it fails. ``joints`` default to WorkPartner's
    (``description`` overrides both); ``log_path``: optional BLF/ASC/... log of all traffic via
    ``can.Logger`` (the master heartbeat, sent by the interface's periodic task, is not in it).
    ``pace``: ``command()`` never sends SYNCs closer than one period (default: on, except on the
    in-process ``virtual`` interface, where the emulated drives' time is virtual)."""
    if not (isinstance(sync_rate_hz, (int, float)) and 20.0 <= sync_rate_hz <= 500.0):
        raise ValueError(f"sync_rate_hz must be within [20, 500] Hz, got {sync_rate_hz!r}")
    if description is None:
        base = workpartner_description()
        if joints is not None and tuple(joints) != base.joints:
            home = tuple(min(max(0.0, j.q_min_rad), j.q_max_rad) for j in joints)
            base = ArmDescription("elmo", tuple(joints), base.gravity_m_s2, home, base.task_axes)
        description = base
    if len(node_ids) != description.nq or len(set(node_ids)) != len(node_ids):
        raise ValueError(f"node_ids must be {description.nq} distinct ids, got {node_ids!r}")
    if not all(1 <= n <= 126 for n in node_ids):
        raise ValueError(f"node_ids must be within [1, 126], got {node_ids!r}")
    for name, ms in (("heartbeat_ms", heartbeat_ms), ("master_heartbeat_ms", master_heartbeat_ms)):
        if not (isinstance(ms, int) and 10 <= ms <= 10_000):
            raise ValueError(f"{name} must be an integer within [10, 10000] ms, got {ms!r}")
    if not (math.isfinite(sdo_timeout_s) and 0.01 <= sdo_timeout_s <= 10.0):
        raise ValueError(f"sdo_timeout_s must be within [0.01, 10] s, got {sdo_timeout_s!r}")
    kwargs: dict[str, object] = {"interface": interface, "channel": channel}
    if interface != "virtual":
        kwargs["bitrate"] = bitrate
    bus = can.Bus(**kwargs)  # type: ignore[arg-type]
    net = _Network(bus)
    net.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
    net.NOTIFIER_CYCLE = 0.05  # close() waits for the notifier: keep it short
    if log_path is not None:
        net.tx_log = _LockedLogger(log_path)
        net.listeners.append(net.tx_log)  # type: ignore[arg-type]
    arm = ElmoArm(
        description,
        net,
        tuple(node_ids),
        float(sync_rate_hz),
        heartbeat_ms=heartbeat_ms,
        master_heartbeat_ms=master_heartbeat_ms,
        sdo_timeout_s=sdo_timeout_s,
        boot_timeout_s=boot_timeout_s,
        wrench_source=wrench_source,
        on_close=on_close,
        pace=interface != "virtual" if pace is None else pace,
    )
    net.listeners.append(_ErrorFrames(arm))  # type: ignore[arg-type]
    net.connect()
    arm.start()
    return arm
