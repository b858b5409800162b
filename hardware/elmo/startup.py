"""Start-up and configuration of one Elmo drive by SDO (at open, and again after the drive rebooted).

Per drive: SDO reads of identity 0x1018 sub1..4, supported modes 0x6502, rated current 0x6075 and position
actual 0x6064; mode interpolated position (7) when 0x6502 offers it (0x60C2 = SYNC period in ms), else profile
position (1), confirmed by reading 0x6061; TPDO1 = statusword 0x6041 + position actual 0x6064 + current actual
0x6078 and TPDO3 = velocity actual 0x606C on every SYNC (transmission type 1); RPDO1 = controlword 0x6040 +
set-point (0x60C1 sub1 in IP, 0x607A in PP), asynchronous (255) so a controlword acts at once; producer
heartbeat 0x1017 and consumer heartbeat 0x1016 (the console's heartbeat 0x700 + 127). That is 26 SDO writes
in IP mode (24 in PP). Nothing here enables a drive.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

from hardware.base import ArmError
from hardware.description import JointSpec
from hardware.elmo import cia402
from hardware.elmo import objects as ob
from hardware.elmo.link import SdoAccess

#: (index, subindex, bits) of the objects the driver maps into each PDO.
TPDO1_ENTRIES = ((ob.STATUSWORD, 0, 16), (ob.POSITION_ACTUAL, 0, 32), (ob.CURRENT_ACTUAL, 0, 16))
TPDO3_ENTRIES = ((ob.VELOCITY_ACTUAL, 0, 32),)
#: Transmission types: TPDOs on every SYNC, RPDO1 asynchronous (acts on reception).
TPDO_TRANSMISSION = 1
RPDO_TRANSMISSION = 255
MODE_CONFIRM_TIMEOUT_S = 0.5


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
    position_counts: int


@dataclass(frozen=True)
class DriveConfig:
    """What the driver writes into every drive: SYNC period [s] (-> 0x60C2 in ms), producer heartbeat 0x1017
    [ms], and the master heartbeat period [ms] (the drives consume it with 3 periods of tolerance)."""

    period_s: float
    heartbeat_ms: int
    master_heartbeat_ms: int

    @property
    def ip_period_ms(self) -> int:
        return max(1, min(255, round(self.period_s * 1000.0)))

    @property
    def consumer_heartbeat(self) -> int:
        """0x1016 sub1: master node-id << 16 | tolerated silence [ms]."""
        return (ob.MASTER_NODE_ID << 16) | (3 * self.master_heartbeat_ms)


def rpdo1_entries(mode: int) -> tuple[tuple[int, int, int], ...]:
    """Controlword + the set-point object of ``mode`` (IP data record sub1, or target position in PP)."""
    setpoint = (ob.IP_DATA, 1) if mode == cia402.MODE_INTERPOLATED_POSITION else (ob.TARGET_POSITION, 0)
    return ((ob.CONTROLWORD, 0, 16), (*setpoint, 32))


def choose_mode(name: str, supported_modes: int) -> int:
    """IP (7) when 0x6502 offers it, else PP (1); ArmError when neither."""
    if supported_modes >> 6 & 1:
        return cia402.MODE_INTERPOLATED_POSITION
    if supported_modes & 1:
        return cia402.MODE_PROFILE_POSITION
    raise ArmError(f"{name}: supported modes 0x6502 = 0x{supported_modes:08X} offer neither IP (7) nor PP (1)")


def configure_drive(sdo: SdoAccess, i: int, node_id: int, joint: JointSpec, cfg: DriveConfig) -> DriveInfo:
    """The module docstring's sequence on drive ``i`` (pre-operational); ArmError naming node and object."""
    name = sdo.names[i]
    ident = [sdo.read(i, ob.IDENTITY, s, "<I") for s in (1, 2, 3, 4)]
    modes = sdo.read(i, ob.SUPPORTED_MODES, 0, "<I")
    rated = sdo.read(i, ob.RATED_CURRENT, 0, "<I")
    if rated <= 0:
        raise ArmError(f"{name}: motor rated current 0x6075 reads {rated} mA")
    position = sdo.read(i, ob.POSITION_ACTUAL, 0, "<i")
    mode = choose_mode(name, modes)
    if mode == cia402.MODE_INTERPOLATED_POSITION:
        sdo.write(i, ob.IP_PERIOD, 1, struct.pack("<B", cfg.ip_period_ms))
        sdo.write(i, ob.IP_PERIOD, 2, struct.pack("<b", -3))
    sdo.write(i, ob.MODES_OF_OPERATION, 0, struct.pack("<b", mode))
    _confirm_mode(sdo, i, mode)
    map_pdo(sdo, i, ob.TPDO1_COMM, ob.TPDO1_MAP, ob.TPDO1_BASE + node_id, TPDO_TRANSMISSION, TPDO1_ENTRIES)
    map_pdo(sdo, i, ob.TPDO3_COMM, ob.TPDO3_MAP, ob.TPDO3_BASE + node_id, TPDO_TRANSMISSION, TPDO3_ENTRIES)
    map_pdo(sdo, i, ob.RPDO1_COMM, ob.RPDO1_MAP, ob.RPDO1_BASE + node_id, RPDO_TRANSMISSION, rpdo1_entries(mode))
    sdo.write(i, ob.PRODUCER_HEARTBEAT, 0, struct.pack("<H", cfg.heartbeat_ms))
    sdo.write(i, ob.CONSUMER_HEARTBEAT, 1, struct.pack("<I", cfg.consumer_heartbeat))
    vendor, product, revision, serial = ident
    return DriveInfo(node_id, joint.name, vendor, product, revision, serial, modes, rated, mode, position)


def _confirm_mode(sdo: SdoAccess, i: int, mode: int) -> None:
    """canopen's op_mode setter swallows errors (FIELD-NOTES): read 0x6061 back until it shows ``mode``."""
    deadline = time.monotonic() + MODE_CONFIRM_TIMEOUT_S
    while True:
        shown = sdo.read(i, ob.MODES_DISPLAY, 0, "<b")
        if shown == mode:
            return
        if time.monotonic() > deadline:
            raise ArmError(f"{sdo.names[i]}: modes of operation display 0x6061 shows {shown}, wanted {mode}")
        time.sleep(0.01)


def map_pdo(
    sdo: SdoAccess,
    i: int,
    comm: int,
    mapping: int,
    cob: int,
    trans: int,
    entries: tuple[tuple[int, int, int], ...],
) -> None:
    """CiA 301 PDO (re)mapping: invalidate, transmission type, clear map, entries, count, validate."""
    sdo.write(i, comm, 1, struct.pack("<I", cob | ob.COB_ID_INVALID))
    sdo.write(i, comm, 2, struct.pack("<B", trans))
    sdo.write(i, mapping, 0, b"\x00")
    for sub, (index, subindex, bits) in enumerate(entries, 1):
        sdo.write(i, mapping, sub, struct.pack("<I", index << 16 | subindex << 8 | bits))
    sdo.write(i, mapping, 0, struct.pack("<B", len(entries)))
    sdo.write(i, comm, 1, struct.pack("<I", cob))
