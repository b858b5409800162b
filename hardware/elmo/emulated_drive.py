"""The CiA 402 side of one emulated Elmo-like drive (``EmulatedDrive``), used by ``emulator.DriveEmulator``.

Its state machine decodes controlwords with ``cia402.command_of``; statuswords come from
``cia402.STATUSWORD_OF``; IP (7) and PP (1) set-points; the PDO layout as the master mapped it (read from the
object dictionary); its error history 0x1003. All methods run under the emulator's lock.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Protocol

import canopen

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


class EmulatorSide(Protocol):
    """What a drive uses of its emulator (``hardware.elmo.emulator.DriveEmulator``): the bus, its RPDO handler,
    whether the drives are silent (bus-off) and whether a simulated arm drives them."""

    network: canopen.Network
    silent: bool

    @property
    def sim_driven(self) -> bool: ...

    def on_rpdo(self, can_id: int, data: bytearray, ts: float) -> None: ...


#: 0x6502 of a SimplIQ Whistle: PP, PV, TQ, HM, IP (bits mode-1); PP-only variant: PP, PV, TQ, HM.
MODES_SIMPLIQ = 0x6D
MODES_NO_IP = 0x2D
CAN_ERR_BUSOFF = 0x40
#: Position window for "target reached" [counts].
TARGET_WINDOW_COUNTS = 100
_FMT = {8: "b", 16: "h", 32: "i"}


@dataclass
class _Mapped:
    index: int
    subindex: int
    bits: int


class EmulatedDrive:
    """The 402 side of one emulated drive. All methods run under the emulator's lock."""

    def __init__(self, emu: EmulatorSide, node: canopen.LocalNode, units: JointUnits, modes: int) -> None:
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
