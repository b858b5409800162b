"""Print a CAN log (BLF, ASC, ... anything ``can.LogReader`` reads) decoded as CANopen, by node.

``wpconsole can-replay LOG`` calls ``main([LOG, ...])``. Decodes NMT, SYNC, EMCY (with the error-code
text), TPDO1/TPDO3/RPDO1 as this driver maps them (statusword + position + current; velocity; controlword
+ set-point), other PDOs as raw bytes, SDO requests/responses/aborts (index, sub-index, object name,
value), heartbeat and boot-up, the console's own heartbeat (0x700 + 127), and error frames.
"""

from __future__ import annotations

import argparse
import struct
import sys

import can

from hardware.elmo import cia402
from hardware.elmo import objects as ob

SDO_ABORTS = {
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid",
    0x06010000: "unsupported access",
    0x06010001: "read of a write-only object",
    0x06010002: "write of a read-only object",
    0x06020000: "object does not exist",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "PDO length exceeded",
    0x06070010: "data type / length mismatch",
    0x06090011: "sub-index does not exist",
    0x06090030: "value range exceeded",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored",
    0x08000022: "data cannot be transferred in the present device state",
}


def _obj(index: int, sub: int) -> str:
    return f"0x{index:04X}sub{sub} ({ob.object_name(index)})"


def _sdo(data: bytes, request: bool) -> str:
    if len(data) < 4:
        return "SDO (short frame)"
    cmd = data[0]
    index, sub = struct.unpack_from("<HB", data, 1)
    value = int.from_bytes(data[4:8], "little")
    cs = cmd >> 5
    if cmd == 0x80:
        return f"SDO abort {_obj(index, sub)}: 0x{value:08X} {SDO_ABORTS.get(value, '')}".rstrip()
    if request:
        if cs == 1:
            return f"SDO write {_obj(index, sub)} = 0x{_expedited(cmd, value):X}"
        if cs == 2:
            return f"SDO read {_obj(index, sub)}"
        return f"SDO request 0x{cmd:02X} (segment/block)"
    if cs == 2:
        return f"SDO read reply {_obj(index, sub)} = 0x{_expedited(cmd, value):X}"
    if cs == 3:
        return f"SDO write ack {_obj(index, sub)}"
    return f"SDO response 0x{cmd:02X} (segment/block)"


def _expedited(cmd: int, value: int) -> int:
    """The data of an expedited SDO frame: 4 bytes, or 4 - n when the size bit says n bytes are unused."""
    n = 4 - ((cmd >> 2) & 3) if cmd & 0x03 == 0x03 else 4
    return value & ((1 << (8 * n)) - 1)


def decode_frame(msg: can.Message) -> str:
    """One frame as CANopen text, e.g. ``node 3 TPDO1 statusword 0x0237 (operation enabled) ...``."""
    if msg.is_error_frame:
        return f"error frame (class 0x{msg.arbitration_id:03X}{', bus-off' if msg.arbitration_id & 0x40 else ''})"
    cid, data = msg.arbitration_id, bytes(msg.data)
    func, node = cid & 0x780, cid & 0x7F
    if cid == ob.NMT_COB and len(data) >= 2:
        target = "all nodes" if data[1] == 0 else f"node {data[1]}"
        return f"NMT {ob.NMT_COMMAND_NAMES.get(data[0], f'0x{data[0]:02X}')} -> {target}"
    if cid == ob.SYNC_COB:
        return "SYNC" + (f" counter {data[0]}" if data else "")
    if func == 0x080 and len(data) >= 3:
        code, reg = struct.unpack_from("<HB", data)
        return (
            f"node {node} EMCY 0x{code:04X} ({ob.emcy_text(code)}), error register 0x{reg:02X}, data {data[3:].hex()}"
        )
    if func == ob.TPDO1_BASE and len(data) == 8:
        sw, pos, cur = struct.unpack("<Hih", data)
        return (
            f"node {node} TPDO1 statusword 0x{sw:04X} ({cia402.decode(sw).value}), position {pos} counts, "
            f"current {cur} per-mille"
        )
    if func == ob.RPDO1_BASE and len(data) == 6:
        cw, sp = struct.unpack("<Hi", data)
        return f"node {node} RPDO1 controlword 0x{cw:04X}, set-point {sp} counts"
    if func == ob.TPDO3_BASE and len(data) == 4:
        return f"node {node} TPDO3 velocity {struct.unpack('<i', data)[0]} counts/s"
    if func in (0x180, 0x280, 0x380, 0x480):
        return f"node {node} TPDO{(func - 0x180) // 0x100 + 1} {data.hex()}"
    if func in (0x200, 0x300, 0x400, 0x500):
        return f"node {node} RPDO{(func - 0x200) // 0x100 + 1} {data.hex()}"
    if func == ob.SDO_TX_BASE:
        return f"node {node} {_sdo(data, request=False)}"
    if func == ob.SDO_RX_BASE:
        return f"node {node} {_sdo(data, request=True)}"
    if func == ob.HEARTBEAT_BASE and data:
        state = data[0] & 0x7F
        if state == 0:
            return f"node {node} boot-up"
        if node == ob.MASTER_NODE_ID:
            return f"console heartbeat (node {node}) {ob.NMT_STATE_NAMES.get(state, f'state {state}')}"
        return f"node {node} heartbeat {ob.NMT_STATE_NAMES.get(state, f'state {state}')}"
    return f"id 0x{cid:03X} {data.hex()}"


def main(argv: list[str]) -> int:
    """Print LOG decoded; returns 0, or 2 when the log cannot be read."""
    parser = argparse.ArgumentParser(prog="wpconsole can-replay", description="Print a CAN log decoded as CANopen.")
    parser.add_argument("log", help="a log file python-can reads (.blf, .asc, .csv, .log, ...)")
    parser.add_argument("--node", type=int, default=None, help="only frames of this node-id")
    parser.add_argument("--limit", type=int, default=None, help="stop after this many frames")
    args = parser.parse_args(argv)
    count = 0
    try:
        t0 = None
        for msg in can.LogReader(args.log):
            if args.node is not None and (msg.arbitration_id & 0x7F) != args.node:
                continue
            t0 = msg.timestamp if t0 is None else t0
            print(
                f"{msg.timestamp - t0:10.6f}  {msg.arbitration_id:03X} [{msg.dlc}] {bytes(msg.data).hex():<16}  "
                f"{decode_frame(msg)}"
            )
            count += 1
            if args.limit is not None and count >= args.limit:
                break
    except (OSError, ValueError, can.CanError) as exc:
        print(f"can-replay: cannot read {args.log}: {exc}", file=sys.stderr)
        return 2
    print(f"{count} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
