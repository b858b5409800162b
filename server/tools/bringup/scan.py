"""Bring-up stages 1 and 2, by SDO on drives that the driver's start-up has just configured (nothing enabled):

1. scan each node: identity 0x1018 (from start-up), device type 0x1000, manufacturer software version 0x100A
   where offered, supported modes 0x6502, rated current 0x6075, error register 0x1001 and error history 0x1003,
   heartbeat seen (operational), position within the description's limits;
2. configuration: the PDO mapping and transmission types the driver wrote are read back (TPDO1, TPDO3, RPDO1),
   the mode 0x6061, the SYNC period in 0x60C2 (IP mode), and the velocity source of 0x606C (sensor selection
   code 0x606A) where readable.
"""

from __future__ import annotations

import math
import time

from hardware.base import ArmError
from hardware.elmo import ElmoArm, cia402
from hardware.elmo import objects as ob
from hardware.elmo import startup as su
from server.tools.bringup.report import Check, Report

HEARTBEAT_WAIT_S = 0.5


def _u32(arm: ElmoArm, i: int, index: int, sub: int) -> int:
    return arm.sdo.read(i, index, sub, "<I")


def scan(arm: ElmoArm, report: Report) -> None:
    """Stage 1 for every node."""
    for i, nid in enumerate(arm.node_ids):
        info = arm.drive_info[i]
        joint = arm.description.joints[i]
        try:
            values: dict[str, object] = {
                "vendor_id": f"0x{info.vendor_id:08X}",
                "product_code": f"0x{info.product_code:08X}",
                "revision": f"0x{info.revision:08X}",
                "serial": f"0x{info.serial:08X}",
                "device_type": f"0x{_u32(arm, i, ob.DEVICE_TYPE, 0):08X}",
                "supported_modes": f"0x{info.supported_modes:08X}",
                "rated_current_ma": info.rated_current_ma,
            }
            try:
                values["software_version"] = arm.sdo.read_bytes(i, ob.SOFTWARE_VERSION, 0).decode("ascii", "replace")
            except ArmError:
                values["software_version"] = "not offered"
            register = arm.sdo.read(i, ob.ERROR_REGISTER, 0, "<B")
            n_errors = arm.sdo.read(i, ob.ERROR_HISTORY, 0, "<B")
            history = [f"0x{_u32(arm, i, ob.ERROR_HISTORY, k):08X}" for k in range(1, min(n_errors, 2) + 1)]
        except ArmError as exc:
            report.add(Check("scan", nid, "identity and objects", "fail", str(exc)))
            continue
        device_402 = int(values["device_type"], 16) & 0xFFFF == 402  # type: ignore[call-overload]
        modes_ok = bool(info.supported_modes & 1 or info.supported_modes >> 6 & 1)
        ok = device_402 and modes_ok and register == 0
        why = [] if ok else ["device type is not CiA 402"] * (not device_402) + ["no PP/IP mode"] * (not modes_ok)
        if register:
            why.append(f"error register 0x{register:02X} set")
        values |= {"error_register": f"0x{register:02X}", "error_history": history}
        report.add(
            Check("scan", nid, "identity and objects", "pass" if ok else "fail", "; ".join(why) or joint.name, values)
        )
        report.add(_heartbeat(arm, i))
        report.add(_position(arm, i))


def _heartbeat(arm: ElmoArm, i: int) -> Check:
    nid = arm.node_ids[i]
    sup = arm.supervisor
    deadline = time.monotonic() + HEARTBEAT_WAIT_S
    while sup.hb_state[i] != ob.NMT_OPERATIONAL_STATE and time.monotonic() < deadline:
        time.sleep(0.01)
    state = sup.hb_state[i]
    seen = state == ob.NMT_OPERATIONAL_STATE
    return Check(
        "scan",
        nid,
        "heartbeat",
        "pass" if seen else "fail",
        f"0x{ob.HEARTBEAT_BASE + nid:03X} " + ("operational" if seen else f"state {state} (not operational)"),
        {"state": ob.NMT_STATE_NAMES.get(state, str(state)), "producer_ms": arm.config.heartbeat_ms},
    )


def _position(arm: ElmoArm, i: int) -> Check:
    nid, j = arm.node_ids[i], arm.description.joints[i]
    q = arm.read().q_rad[i]
    ok = j.q_min_rad <= q <= j.q_max_rad
    msg = "within the joint limits" if ok else "outside the joint limits: zero offset or direction wrong?"
    values = {"q_deg": math.degrees(q), "limits_deg": [math.degrees(j.q_min_rad), math.degrees(j.q_max_rad)]}
    return Check("scan", nid, "position", "pass" if ok else "fail", msg, values)


def configuration(arm: ElmoArm, report: Report) -> None:
    """Stage 2 for every node: what start-up wrote, read back."""
    for i, nid in enumerate(arm.node_ids):
        mode = arm.drive_info[i].mode
        expected = {
            "TPDO1": (ob.TPDO1_COMM, ob.TPDO1_MAP, ob.TPDO1_BASE + nid, su.TPDO_TRANSMISSION, su.TPDO1_ENTRIES),
            "TPDO3": (ob.TPDO3_COMM, ob.TPDO3_MAP, ob.TPDO3_BASE + nid, su.TPDO_TRANSMISSION, su.TPDO3_ENTRIES),
            "RPDO1": (ob.RPDO1_COMM, ob.RPDO1_MAP, ob.RPDO1_BASE + nid, su.RPDO_TRANSMISSION, su.rpdo1_entries(mode)),
        }
        for name, (comm, mapping, cob, trans, entries) in expected.items():
            report.add(_pdo_check(arm, i, name, comm, mapping, cob, trans, entries))
        report.add(_mode_check(arm, i, mode))
        report.add(_velocity_source(arm, i))


def _pdo_check(
    arm: ElmoArm, i: int, name: str, comm: int, mapping: int, cob: int, trans: int, entries: tuple[tuple[int, ...], ...]
) -> Check:
    nid = arm.node_ids[i]
    try:
        got_cob = _u32(arm, i, comm, 1)
        got_trans = arm.sdo.read(i, comm, 2, "<B")
        n = arm.sdo.read(i, mapping, 0, "<B")
        got = [_u32(arm, i, mapping, k) for k in range(1, n + 1)]
    except ArmError as exc:
        return Check("configuration", nid, f"{name} mapping", "fail", str(exc))
    want = [index << 16 | sub << 8 | bits for index, sub, bits in entries]
    ok = got_cob == cob and got_trans == trans and got == want
    values = {
        "cob_id": f"0x{got_cob:X}",
        "transmission": got_trans,
        "entries": [f"0x{e:08X}" for e in got],
    }
    msg = (
        "accepted as written"
        if ok
        else f"read back differs: want COB 0x{cob:X}, type {trans}, " + str([f"0x{e:08X}" for e in want])
    )
    return Check("configuration", nid, f"{name} mapping", "pass" if ok else "fail", msg, values)


def _mode_check(arm: ElmoArm, i: int, mode: int) -> Check:
    nid = arm.node_ids[i]
    try:
        shown = arm.sdo.read(i, ob.MODES_DISPLAY, 0, "<b")
        values: dict[str, object] = {"mode": shown}
        ok = shown == mode
        if mode == cia402.MODE_INTERPOLATED_POSITION:
            period_ms = arm.sdo.read(i, ob.IP_PERIOD, 1, "<B")
            index = arm.sdo.read(i, ob.IP_PERIOD, 2, "<b")
            values |= {"ip_period": f"{period_ms} x 10^{index} s", "sync_period_ms": 1000 * arm.period_s}
            ok = ok and period_ms * 10.0**index == round(arm.period_s * 1000) / 1000
    except ArmError as exc:
        return Check("configuration", nid, "mode and SYNC period", "fail", str(exc))
    msg = "IP (7), 0x60C2 = the SYNC period" if mode == 7 else "profile position (1): no IP on this drive"
    return Check("configuration", nid, "mode and SYNC period", "pass" if ok else "fail", msg, values)


def _velocity_source(arm: ElmoArm, i: int) -> Check:
    nid = arm.node_ids[i]
    try:
        code = arm.sdo.read(i, ob.SENSOR_SELECTION, 0, "<h")
    except ArmError as exc:
        return Check("configuration", nid, "velocity source 0x606C", "skip", f"0x606A not readable ({exc})")
    source = {0: "position encoder", 1: "velocity sensor"}.get(code, f"code {code}")
    return Check(
        "configuration",
        nid,
        "velocity source 0x606C",
        "pass",
        f"0x606A = {code}: {source} (check the drive's velocity filter before --force-source current)",
        {"sensor_selection": code},
    )
