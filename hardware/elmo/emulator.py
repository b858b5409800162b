"""Emulated Elmo-like CiA 402 drives on a python-can bus, backed by ONE simulated arm.

One ``canopen.LocalNode`` per joint gives the SDO server (objects of our EDS), the NMT slave and the
heartbeat producer; this module adds what LocalNode lacks (FIELD-NOTES): PDO mapping writes honoured,
TPDOs sent on SYNC, received RPDOs applied, the 402 state machine, IP (7) and PP (1) motion, the
master-heartbeat consumer and EMCY.

Timing: RPDO1 is asynchronous (transmission type 255): a controlword acts at once, a set-point is
used at the next SYNC. On each SYNC the emulator commands the sim with every drive's set-point
(``sim.command(q)``, one control period of physics), reads it back (``sim.read()``) and sends each
drive's TPDO1 (position actual counts, current actual per-mille, statusword) and TPDO3 (velocity actual
counts/s, the sim's velocity readout at the SYNC instant) when the master mapped them.

Power mapping onto the one sim (``hardware.Arm`` protocol only): any drive in QUICK STOP ACTIVE or
FAULT -> ``sim.stop()``; all drives out of those again -> ``sim.reset()``; any drive OPERATION ENABLED ->
``sim.enable()``, the joints of the other drives held where their brakes engaged (current 0); otherwise ->
``sim.disable()`` (brakes hold). A sim fault (e.g. its
following-error monitor) puts every drive in FAULT with EMCY 0x8611 / 0x1000.

Fault injection (for tests and ``bringup --sim-fault``): ``inject_emcy`` (optionally persisting through fault
resets until ``clear_cause``), ``stop_heartbeat``, ``abort_sdo``, ``timeout_sdo``, ``drop_tpdo``, ``bus_off`` /
``recover_bus``, ``refuse_enable``, ``reboot`` (power cycle: defaults, boot-up), ``reverse_direction``.
``sync_times_s`` keeps the reception time of each SYNC (the emulated drives' clock). The virtual bus has no
error states, so bus-off is simulated as a real controller would show it: one error frame carrying the
SocketCAN bus-off class (``CAN_ERR_BUSOFF`` = 0x40 in the id) goes out, then the emulated drives fall silent
(no heartbeat, SDO, TPDO or EMCY) until ``recover_bus()``.
"""

from __future__ import annotations

import collections
import dataclasses
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from hardware.base import Arm
from hardware.description import ArmDescription
from hardware.elmo import objects as ob
from hardware.elmo.cia402 import (
    CW_BIT4,
    CW_FAULT_RESET,
    MODE_INTERPOLATED_POSITION,
    MODE_PROFILE_POSITION,
    STATUSWORD_OF,
    SW_BIT12,
    SW_REMOTE,
    SW_TARGET_REACHED,
    Command,
    State,
    command_of,
)
from hardware.elmo.units import JointUnits

#: 0x6502 of a SimplIQ Whistle: PP, PV, TQ, HM, IP (bits mode-1); PP-only variant: PP, PV, TQ, HM.
MODES_SIMPLIQ = 0x6D
MODES_NO_IP = 0x2D
CAN_ERR_BUSOFF = 0x40
#: Position window for "target reached" [counts].
TARGET_WINDOW_COUNTS = 100
_FMT = {8: "b", 16: "h", 32: "i"}
SYNC_TIMES_KEPT = 20_000


@dataclass
class _Mapped:
    index: int
    subindex: int
    bits: int


class EmulatedDrive:
    """The 402 side of one emulated drive. All methods run under the emulator's lock."""

    def __init__(self, emu: DriveEmulator, node: canopen.LocalNode, units: JointUnits, modes: int) -> None:
        self.emu = emu
        self.node = node
        self.units = units
        self.modes = modes
        self.state = State.SWITCH_ON_DISABLED
        self.mode = 0
        self.cw = 0
        self.ip_counts = 0
        self.pp_counts = 0
        self.hold_counts = 0
        #: Where the brake holds this joint while its drive is not enabled (another drive may drive the sim).
        self.brake_counts = 0
        self.pos_counts = 0
        self.current_raw = 0
        self.vel_counts_s = 0
        self.error_code = 0
        self.error_register = 0
        self.motor_fault_reason = 0
        self.setpoint_ack = False
        self.pp_pending = 0
        #: (COB-ID, transmission type, mapping) of TPDO1 and TPDO3.
        self.tpdos: list[tuple[int, int, list[_Mapped]]] = []
        self.rpdo: list[_Mapped] = []
        self.rpdo_cob = 0
        self.consumer_ms = 0
        self.master_id = 0
        self.dirty = True
        # Fault injection.
        self.sdo_aborts: dict[tuple[int, int | None], int] = {}
        self.sdo_silent = False
        self.drop_tpdos = 0  # number of SYNC answers (TPDO1 + TPDO3) to drop; -1 = all
        #: EMCY codes of past faults, newest first (0x1003, two entries as in our EDS).
        self.error_history: list[int] = []
        self.fault_persists = False  # a fault reset does not clear the fault (its cause is still there)
        self.refuse_enable = False  # enable operation acts as switch on (e.g. the enable input is off)

    @property
    def nid(self) -> int:
        return int(self.node.id or 0)

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    def statusword(self) -> int:
        sw = STATUSWORD_OF[self.state] | SW_REMOTE
        if self.state is State.OPERATION_ENABLED:
            if self.mode == MODE_INTERPOLATED_POSITION and self.cw & CW_BIT4:
                sw |= SW_BIT12
            if self.mode == MODE_PROFILE_POSITION:
                if self.setpoint_ack:
                    sw |= SW_BIT12
                if abs(self.pos_counts - self.pp_counts) <= TARGET_WINDOW_COUNTS:
                    sw |= SW_TARGET_REACHED
        return sw

    def value(self, index: int, subindex: int) -> int | None:
        """Dynamic object values (SDO reads and TPDO packing); None = stored/EDS value."""
        return {
            ob.STATUSWORD: self.statusword(),
            ob.CONTROLWORD: self.cw,
            ob.MODES_DISPLAY: self.mode,
            ob.MODES_OF_OPERATION: self.mode,
            ob.POSITION_ACTUAL: self.pos_counts,
            ob.CURRENT_ACTUAL: self.current_raw,
            ob.ERROR_CODE: self.error_code,
            ob.ERROR_REGISTER: self.error_register,
            ob.ERROR_HISTORY: self._history(subindex),
            ob.TARGET_POSITION: self.pp_counts,
            ob.VELOCITY_ACTUAL: self.vel_counts_s,
            ob.IP_DATA: self.ip_counts if subindex == 1 else None,
            ob.ELMO_EXTENDED_ERROR: self.motor_fault_reason if subindex == 5 else None,
        }.get(index)

    def _history(self, subindex: int) -> int:
        if subindex == 0:
            return len(self.error_history)
        return self.error_history[subindex - 1] if subindex <= len(self.error_history) else 0

    # --- controlword ---------------------------------------------------------------------------------

    def apply_controlword(self, cw: int) -> None:
        self._apply_controlword(cw)
        if self.state is not State.OPERATION_ENABLED and not self.emu.sim_driven:
            self.brake_counts = self.pos_counts

    def _apply_controlword(self, cw: int) -> None:
        prev, self.cw = self.cw, cw
        s, command = self.state, command_of(cw)
        if s is State.OPERATION_ENABLED and command is not Command.ENABLE_OPERATION:
            self.brake_counts = self.pos_counts  # leaves operation: the brake holds it here
        if s is State.FAULT:
            edge = command is Command.FAULT_RESET and not prev & CW_FAULT_RESET  # rising edge of bit 7
            if edge and not self.fault_persists:
                self.state = State.SWITCH_ON_DISABLED
                self.error_code = self.error_register = self.motor_fault_reason = 0
                self.node.emcy.reset()  # EMCY 0x0000: error reset
            return
        if command is Command.FAULT_RESET:
            return
        if command is Command.DISABLE_VOLTAGE:
            self.state = State.SWITCH_ON_DISABLED
        elif command is Command.QUICK_STOP:
            moving = s in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
            self.state = State.QUICK_STOP_ACTIVE if moving else State.SWITCH_ON_DISABLED
        elif s is State.QUICK_STOP_ACTIVE:
            pass  # quick stop option code 6: stay until disable voltage
        elif command is Command.SHUTDOWN:
            self.state = State.READY
        elif command is Command.SWITCH_ON or (command is Command.ENABLE_OPERATION and self.refuse_enable):
            if s in (State.READY, State.SWITCHED_ON, State.OPERATION_ENABLED):
                self.state = State.SWITCHED_ON
        elif s in (State.READY, State.SWITCHED_ON, State.OPERATION_ENABLED):  # enable operation
            if s is not State.OPERATION_ENABLED:
                self.hold_counts = self.pos_counts
                self.ip_counts = self.pp_counts = self.pos_counts
            self.state = State.OPERATION_ENABLED
        if self.state is State.OPERATION_ENABLED and self.mode == MODE_PROFILE_POSITION:
            if cw & CW_BIT4 and not prev & CW_BIT4:
                self.pp_counts = self.pp_pending
                self.setpoint_ack = True
            elif not cw & CW_BIT4:
                self.setpoint_ack = False

    def fault(self, code: int, reason: int = 0) -> None:
        """Enter FAULT and send EMCY ``code`` (0x603F = code, 0x2081 sub5 = reason)."""
        self.state = State.FAULT
        self.error_code = code
        self.error_register = 0x01 | (0x10 if code & 0xFF00 == 0x8100 else 0)
        self.motor_fault_reason = reason
        self.error_history = [code, *self.error_history][:2]
        if not self.emu.silent:
            self.node.emcy.send(code, self.error_register, struct.pack("<I", reason)[:4] + b"\x00")

    def target_counts(self) -> int:
        if self.state is not State.OPERATION_ENABLED:
            return self.brake_counts
        if self.mode == MODE_INTERPOLATED_POSITION:
            return self.ip_counts if self.cw & CW_BIT4 else self.hold_counts
        if self.mode == MODE_PROFILE_POSITION:
            return self.pp_counts
        return self.hold_counts

    # --- PDO layout from the object dictionary ---------------------------------------------------------

    def _u(self, index: int, subindex: int) -> int:
        return int.from_bytes(self.node.get_data(index, subindex), "little")

    def _mapping(self, index: int) -> list[_Mapped]:
        out = []
        for sub in range(1, self._u(index, 0) + 1):
            entry = self._u(index, sub)
            out.append(_Mapped(entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF))
        return out

    def rebuild(self) -> None:
        self.tpdos = [
            (self._u(comm, 1), self._u(comm, 2), self._mapping(mapping))
            for comm, mapping in ((ob.TPDO1_COMM, ob.TPDO1_MAP), (ob.TPDO3_COMM, ob.TPDO3_MAP))
        ]
        self.rpdo = self._mapping(ob.RPDO1_MAP)
        cob = self._u(ob.RPDO1_COMM, 1)
        if cob != self.rpdo_cob:
            net = self.emu.network
            if self.rpdo_cob and not self.rpdo_cob & ob.COB_ID_INVALID:
                net.unsubscribe(self.rpdo_cob & 0x7FF, self.emu.on_rpdo)
            if not cob & ob.COB_ID_INVALID:
                net.subscribe(cob & 0x7FF, self.emu.on_rpdo)
            self.rpdo_cob = cob
        self.dirty = False

    def pack_tpdos(self) -> list[tuple[int, bytes]]:
        """(COB-ID, payload) of every valid TPDO sent on SYNC (transmission type 1..240)."""
        out = []
        for cob, trans, mapping in self.tpdos:
            if cob & ob.COB_ID_INVALID or not 1 <= trans <= 240:
                continue
            data = b""
            for m in mapping:
                v = self.value(m.index, m.subindex)
                fmt = _FMT[m.bits]
                if m.index in (ob.STATUSWORD, ob.CONTROLWORD):
                    fmt = fmt.upper()
                data += struct.pack("<" + fmt, v or 0)
            out.append((cob & 0x7FF, data))
        return out

    def apply_rpdo(self, data: bytes | bytearray) -> None:
        offset, cw = 0, None
        for m in self.rpdo:
            fmt = "<" + _FMT[m.bits]
            (v,) = struct.unpack_from(fmt.upper() if m.index == ob.CONTROLWORD else fmt, data, offset)
            offset += m.bits // 8
            if m.index == ob.CONTROLWORD:
                cw = v
            elif m.index == ob.IP_DATA:
                self.ip_counts = v
            elif m.index == ob.TARGET_POSITION:
                self.pp_pending = v
        if cw is not None:
            self.apply_controlword(cw)


class DriveEmulator:
    """Emulated drives for every joint of ``desc`` on python-can bus ``channel`` (``interface``).

    sim: the one simulated arm (``hardware.Arm``) that moves; node_ids: one per joint;
    profile_position_only: the drives offer no IP mode (0x6502 without bit 6).
    """

    def __init__(
        self,
        desc: ArmDescription,
        sim: Arm,
        channel: str,
        *,
        interface: str = "virtual",
        node_ids: tuple[int, ...] | None = None,
        profile_position_only: bool = False,
        wrench_side_channel: bool = True,
    ) -> None:
        ids = tuple(range(1, desc.nq + 1)) if node_ids is None else tuple(node_ids)
        if len(ids) != desc.nq:
            raise ValueError(f"node_ids: one per joint ({desc.nq}), got {ids!r}")
        self.sim = sim
        self.desc = desc
        self.lock = threading.RLock()
        self.silent = False
        self.sync_count = 0
        self.last_wrench: np.ndarray | None = None
        self._wrench = wrench_side_channel
        self._sim_mode = "disabled"
        self._sim_faults_seen = 0
        #: Monotonic time of the last master heartbeat received (0: none yet; the consumer check starts with it).
        self.last_master_heartbeat_s = 0.0
        #: Reception times of the last SYNC frames [s, the bus's timestamps]: the emulated drives' clock.
        self.sync_times_s: collections.deque[float] = collections.deque(maxlen=SYNC_TIMES_KEPT)
        self._bus = can.Bus(interface=interface, channel=channel)
        self.network = canopen.Network(self._bus)
        self.network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
        self.network.NOTIFIER_CYCLE = 0.05
        self.network.connect()
        eds = ob.eds_path()
        modes = MODES_NO_IP if profile_position_only else MODES_SIMPLIQ
        self.drives: dict[int, EmulatedDrive] = {}
        st = sim.read()
        for nid, joint in zip(ids, desc.joints, strict=True):
            node = canopen.LocalNode(nid, canopen.import_od(eds, nid))
            self.network.add_node(node)
            units = JointUnits.from_joint(joint)
            drive = EmulatedDrive(self, node, units, modes)
            node.data_store.setdefault(ob.SUPPORTED_MODES, {})[0] = struct.pack("<I", modes)
            node.data_store.setdefault(ob.RATED_CURRENT, {})[0] = struct.pack("<I", units.rated_current_ma)
            node.data_store.setdefault(ob.IDENTITY, {}).update(
                {2: struct.pack("<I", 0x57484935), 4: struct.pack("<I", 0x00E70000 + nid)}
            )
            drive.pos_counts = drive.brake_counts = units.rad_to_counts(float(st.q_rad[len(self.drives)]))
            node.add_read_callback(self._reader(drive))
            node.add_write_callback(self._writer(drive))
            self.network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)
            self.network.subscribe(node.sdo.rx_cobid, self._sdo_gate(drive))
            self.drives[nid] = drive
        self.network.subscribe(ob.NMT_COB, self.on_nmt)
        self.network.subscribe(ob.SYNC_COB, self.on_sync)
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="elmo-emulator-watchdog", daemon=True)
        self._watchdog.start()
        with self.lock:
            for d in self.drives.values():
                self._boot(d)

    # --- network callbacks (notifier thread): short -------------------------------------------------------

    def _sdo_gate(self, drive: EmulatedDrive) -> Callable[[int, bytearray, float], None]:
        def gate(can_id: int, data: bytearray, ts: float) -> None:
            if drive.sdo_silent or self.silent:
                return
            with self.lock:
                drive.node.sdo.on_request(can_id, data, ts)

        return gate

    def _reader(self, drive: EmulatedDrive) -> Callable[..., int | None]:
        def read(index: int, subindex: int, od: object) -> int | None:
            code = drive.sdo_aborts.get((index, subindex), drive.sdo_aborts.get((index, None)))
            if code is not None:
                raise SdoAbortedError(code)
            return drive.value(index, subindex)

        return read

    def _writer(self, drive: EmulatedDrive) -> Callable[..., None]:
        def write(index: int, subindex: int, od: object, data: bytes) -> None:
            code = drive.sdo_aborts.get((index, subindex), drive.sdo_aborts.get((index, None)))
            if code is not None:
                raise SdoAbortedError(code)
            value = int.from_bytes(data, "little", signed=index == ob.MODES_OF_OPERATION)
            if index == ob.MODES_OF_OPERATION:
                if (
                    value not in (MODE_PROFILE_POSITION, MODE_INTERPOLATED_POSITION)
                    or not drive.modes >> (value - 1) & 1
                ):
                    raise SdoAbortedError(0x06090030)  # value range of parameter exceeded
                drive.mode = value
            elif index == ob.ERROR_HISTORY and subindex == 0 and value == 0:
                drive.error_history = []
            elif index == ob.CONTROLWORD:
                drive.apply_controlword(value)
                self._update_sim_power()
            elif index == ob.CONSUMER_HEARTBEAT and subindex == 1:
                drive.consumer_ms, drive.master_id = value & 0xFFFF, (value >> 16) & 0x7F
                self.network.subscribe(ob.HEARTBEAT_BASE + drive.master_id, self.on_master_heartbeat)
            elif 0x1400 <= index <= 0x1BFF:
                drive.dirty = True

        return write

    def on_nmt(self, can_id: int, data: bytearray, ts: float) -> None:
        cmd, nid = data[0], data[1]
        with self.lock:
            for d in self.drives.values():
                if nid in (0, d.nid) and cmd in (ob.NMT_RESET_NODE, ob.NMT_RESET_COMMUNICATION):
                    self._boot(d, full=cmd == ob.NMT_RESET_NODE)

    def _boot(self, d: EmulatedDrive, full: bool = False) -> None:
        """Reset communication (and the 402 side on reset node), send boot-up, enter pre-operational."""
        keep = (ob.SUPPORTED_MODES, ob.RATED_CURRENT, ob.IDENTITY)
        for index in list(d.node.data_store):
            if (0x1000 <= index <= 0x1FFF or full) and index not in keep:
                del d.node.data_store[index]
        d.node.nmt.stop_heartbeat()
        d.consumer_ms = 0
        d.dirty = True
        if full or d.state is not State.FAULT:
            d.state, d.cw, d.mode = State.SWITCH_ON_DISABLED, 0, 0
        if self.silent:
            return
        d.node.nmt.send_command(ob.NMT_RESET_COMMUNICATION)  # state 0: sends the boot-up frame
        d.node.nmt.send_command(ob.NMT_PRE_OPERATIONAL)

    def on_master_heartbeat(self, can_id: int, data: bytearray, ts: float) -> None:
        self.last_master_heartbeat_s = time.monotonic()

    def on_rpdo(self, can_id: int, data: bytearray, ts: float) -> None:
        with self.lock:
            for d in self.drives.values():
                if d.rpdo_cob & 0x7FF == can_id and d.operational:
                    if d.dirty:
                        d.rebuild()
                    d.apply_rpdo(data)
            self._update_sim_power()

    def on_sync(self, can_id: int, data: bytearray, ts: float) -> None:
        with self.lock:
            if self.silent:
                return
            self.sync_count += 1
            self.sync_times_s.append(ts)
            drives = list(self.drives.values())
            for d in drives:
                if d.dirty:
                    d.rebuild()
            q = np.array([d.units.counts_to_rad(d.target_counts()) for d in drives])
            self.sim.command(q)
            st = self.sim.read()
            if len(st.faults) > self._sim_faults_seen:
                code = 0x8611 if st.faults[-1].code == "following_error" else 0x1000
                for d in drives:
                    if d.state is not State.FAULT:
                        d.fault(code)
                self._update_sim_power()
            self._sim_faults_seen = len(st.faults)
            for i, d in enumerate(drives):
                d.pos_counts = d.units.rad_to_counts(float(st.q_rad[i]))
                driven = d.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
                d.current_raw = d.units.a_to_permille(float(st.current_a[i])) if driven else 0
                if not self.sim_driven and d.state is not State.OPERATION_ENABLED:
                    d.brake_counts = d.pos_counts
                d.vel_counts_s = d.units.rad_s_to_counts_s(float(st.dq_rad_s[i]))
            self.last_wrench = st.wrench if self._wrench else None
            for d in drives:
                if not d.operational:
                    continue
                if d.drop_tpdos:  # the drive's whole SYNC answer is lost
                    d.drop_tpdos -= 1 if d.drop_tpdos > 0 else 0
                    continue
                for cob, payload in d.pack_tpdos():
                    self.network.send_message(cob, payload)

    def _update_sim_power(self) -> None:
        states = [d.state for d in self.drives.values()]
        halted = any(s in (State.FAULT, State.FAULT_REACTION, State.QUICK_STOP_ACTIVE) for s in states)
        if halted:
            if self._sim_mode != "stopped":
                self.sim.stop()
                self._sim_mode = "stopped"
            return
        if self._sim_mode == "stopped":
            self.sim.reset()
            self._sim_faults_seen = 0
            self._sim_mode = "disabled"
        if any(s is State.OPERATION_ENABLED for s in states):  # the others hold at their brake_counts
            if self._sim_mode != "enabled":
                self.sim.enable()
                self._sim_mode = "enabled"
        elif self._sim_mode == "enabled":
            self.sim.disable()
            self._sim_mode = "disabled"

    @property
    def sim_driven(self) -> bool:
        """The sim is enabled (some drive in operation enabled): undriven joints hold at their brakes."""
        return self._sim_mode == "enabled"

    def _watch(self) -> None:
        """Master-heartbeat consumer (0x1016): a drive whose master heartbeat stops faults (EMCY 0x8130)."""
        while not self._stop.wait(0.02):
            with self.lock:
                now = time.monotonic()
                for d in self.drives.values():
                    late = self.last_master_heartbeat_s and now - self.last_master_heartbeat_s > d.consumer_ms / 1000.0
                    if d.consumer_ms and late and d.operational and d.state is not State.FAULT:
                        d.fault(0x8130)
                        self._update_sim_power()

    # --- fault injection -----------------------------------------------------------------------------

    def inject_emcy(self, node_id: int, code: int = 0x7300, reason: int = 0x08, persists: bool = False) -> None:
        """Drive ``node_id`` faults: 0x603F = ``code``, 0x2081 sub5 = ``reason``, EMCY sent. ``persists``: fault
        resets do not clear it until ``clear_cause(node_id)``."""
        with self.lock:
            self.drives[node_id].fault_persists = persists
            self.drives[node_id].fault(code, reason)
            self._update_sim_power()

    def clear_cause(self, node_id: int) -> None:
        """The cause of a persistent fault of ``node_id`` is gone: the next fault reset clears it."""
        self.drives[node_id].fault_persists = False

    def stop_heartbeat(self, node_id: int) -> None:
        """Drive ``node_id`` stops producing its heartbeat (everything else keeps working)."""
        self.drives[node_id].node.nmt.stop_heartbeat()

    def abort_sdo(self, node_id: int, index: int, subindex: int | None = None, code: int = 0x08000020) -> None:
        """SDO access to ``index`` (``subindex``, None = any) of ``node_id`` is aborted with ``code``
        (default 0x08000020: data cannot be transferred or stored)."""
        self.drives[node_id].sdo_aborts[(index, subindex)] = code

    def timeout_sdo(self, node_id: int, silent: bool = True) -> None:
        """The SDO server of ``node_id`` stops answering (the client times out)."""
        self.drives[node_id].sdo_silent = silent

    def drop_tpdo(self, node_id: int, count: int = -1) -> None:
        """Drop the next ``count`` SYNC answers (TPDOs) of ``node_id`` (-1: all until called with 0)."""
        self.drives[node_id].drop_tpdos = count

    def bus_off(self) -> None:
        """The emulated drives' controller goes bus-off: one error frame, then silence."""
        with self.lock:
            self._bus.send(
                can.Message(
                    arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8, data=bytes(8), is_extended_id=False
                )
            )
            self.silent = True
            for d in self.drives.values():
                d.node.nmt.stop_heartbeat()

    def recover_bus(self) -> None:
        """Back from bus-off: the drives talk again (heartbeat restarted, EMCY 0x8140 recovered)."""
        with self.lock:
            self.silent = False
            for d in self.drives.values():
                ms = int.from_bytes(d.node.get_data(ob.PRODUCER_HEARTBEAT, 0), "little")
                d.node.nmt.start_heartbeat(ms)

    def refuse_enable(self, node_id: int, refuse: bool = True) -> None:
        """Drive ``node_id`` will not enter OPERATION ENABLED (enable operation acts as switch on)."""
        self.drives[node_id].refuse_enable = refuse

    def reboot(self, node_id: int) -> None:
        """Drive ``node_id`` loses power and boots again: 402 state and object dictionary back to their
        defaults (no PDO mapping, no heartbeat), boot-up frame, pre-operational."""
        with self.lock:
            self._boot(self.drives[node_id], full=True)
            self._update_sim_power()

    def reverse_direction(self, node_id: int) -> None:
        """Drive ``node_id`` counts the other way than the arm's description says (motor and encoder, e.g. a
        wrong polarity, its zero set at the present pose): the present pose still reads right, but the joint
        moves opposite to its set-points and its current has the other sign."""
        with self.lock:
            d = self.drives[node_id]
            u = d.units
            q = u.counts_to_rad(d.pos_counts)
            zero = round(u.zero_offset_counts + 2 * u.direction * q * u.counts_per_rad)
            d.units = dataclasses.replace(u, direction=-u.direction, zero_offset_counts=zero)
            d.pos_counts = d.brake_counts = d.units.rad_to_counts(q)

    def drive_state(self, node_id: int) -> State:
        return self.drives[node_id].state

    def close(self) -> None:
        """Stop the drives (heartbeats, watchdog) and release the bus. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._watchdog.join(timeout=1.0)
        for d in self.drives.values():
            d.node.nmt.stop_heartbeat()
        self.network.disconnect()
        self.sim.close()
