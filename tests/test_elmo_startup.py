"""Start-up of the Elmo driver checked frame by frame on the bus (a second virtual Bus observes all),
plus the optional traffic log and its CANopen decoder (``hardware.elmo.replay``)."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import can
import numpy as np
import pytest

from hardware.description import workpartner_description
from hardware.elmo import open_elmo_arm, replay
from hardware.elmo.cansim import new_channel_name
from hardware.elmo.emulator import DriveEmulator
from hardware.sim import SimArm

NODES = (1, 2, 3, 4, 5)


def _drain(bus: can.BusABC) -> list[can.Message]:
    """Every frame queued on ``bus`` now (heartbeats keep coming, so never wait for a quiet bus)."""
    out = []
    while (msg := bus.recv(timeout=0)) is not None:
        out.append(msg)
    return out


def _sdo_writes(frames: list[can.Message], nid: int) -> list[tuple[int, int, int]]:
    """(index, subindex, value) of every expedited SDO download the master sent to ``nid``."""
    out = []
    for m in frames:
        if m.arbitration_id == 0x600 + nid and m.data[0] & 0xE0 == 0x20:
            index, sub = struct.unpack_from("<HB", m.data, 1)
            n = 4 - ((m.data[0] >> 2) & 3)
            out.append((index, sub, int.from_bytes(m.data[4 : 4 + n], "little")))
    return out


def _first(frames: list[can.Message], pred: object) -> int:
    return next(i for i, m in enumerate(frames) if pred(m))  # type: ignore[operator]


@pytest.fixture
def bench() -> object:
    desc = workpartner_description()
    chan = new_channel_name()
    observer = can.Bus(interface="virtual", channel=chan)
    emu = DriveEmulator(desc, SimArm(desc, control_period_s=0.004), chan, node_ids=NODES)
    _drain(observer)  # the drives' own power-up boot-ups
    yield desc, chan, observer, emu
    observer.shutdown()
    emu.close()


def test_startup_frame_by_frame(bench: object) -> None:
    desc, chan, observer, _emu = bench  # type: ignore[misc]
    arm = open_elmo_arm("virtual", chan, node_ids=NODES, description=desc)
    try:
        arm.read()
        frames = _drain(observer)
        ids = [m.arbitration_id for m in frames]
        # 1. NMT reset communication to each node, the master's first frames, each answered by a boot-up
        # (0x700+id [0]) after it. The master sends the five resets at once, then waits for the boot-ups: a
        # drive's boot-up may come in between (the emulated drives answer on their own thread).
        master = [(i, m) for i, m in enumerate(frames) if not 0x700 < m.arbitration_id < 0x780]
        assert [bytes(m.data) for _, m in master[:5]] == [bytes([0x82, n]) for n in NODES]
        for k, n in enumerate(NODES):
            boot = _first(frames, lambda m, n=n: m.arbitration_id == 0x700 + n and bytes(m.data) == b"\x00")
            assert boot > master[k][0]
        # 2. The master's heartbeat 0x77F [05] is on the bus before any drive is told to consume it.
        hb = _first(frames, lambda m: m.arbitration_id == 0x77F)
        assert bytes(frames[hb].data) == b"\x05"
        for n in NODES:
            writes = _sdo_writes(frames, n)
            # 3. The SDO writes, in this order: IP period, mode, TPDO1 map, TPDO3 map, RPDO1 map, heartbeats.
            assert writes == [
                (0x60C2, 1, 4),  # 4 ms = 1 / 250 Hz
                (0x60C2, 2, 0xFD),  # -3: milliseconds
                (0x6060, 0, 7),  # interpolated position
                (0x1800, 1, 0x80000180 + n),  # TPDO1 invalid while remapped
                (0x1800, 2, 1),  # on every SYNC
                (0x1A00, 0, 0),
                (0x1A00, 1, 0x60410010),  # statusword
                (0x1A00, 2, 0x60640020),  # position actual
                (0x1A00, 3, 0x60780010),  # current actual
                (0x1A00, 0, 3),
                (0x1800, 1, 0x180 + n),
                (0x1802, 1, 0x80000380 + n),  # TPDO3 (PDO2 is Elmo's binary interpreter)
                (0x1802, 2, 1),
                (0x1A02, 0, 0),
                (0x1A02, 1, 0x606C0020),  # velocity actual
                (0x1A02, 0, 1),
                (0x1802, 1, 0x380 + n),
                (0x1400, 1, 0x80000200 + n),
                (0x1400, 2, 255),
                (0x1600, 0, 0),
                (0x1600, 1, 0x60400010),  # controlword
                (0x1600, 2, 0x60C10120),  # IP data record sub1
                (0x1600, 0, 2),
                (0x1400, 1, 0x200 + n),
                (0x1017, 0, 100),  # producer heartbeat 100 ms
                (0x1016, 1, 0x007F012C),  # consume node 127's heartbeat, 300 ms
            ]
            # Every SDO request got its answer, none aborted.
            answers = [m for m in frames if m.arbitration_id == 0x580 + n]
            requests = [m for m in frames if m.arbitration_id == 0x600 + n]
            assert len(answers) == len(requests) and not any(m.data[0] == 0x80 for m in answers)
            # Reads before the writes: identity 0x1018 sub1..4, 0x6502, 0x6075, 0x6064; mode confirmed from 0x6061.
            reads = [struct.unpack_from("<HB", m.data, 1) for m in requests if m.data[0] == 0x40]
            assert reads[:7] == [
                (0x1018, 1),
                (0x1018, 2),
                (0x1018, 3),
                (0x1018, 4),
                (0x6502, 0),
                (0x6075, 0),
                (0x6064, 0),
            ]
            assert (0x6061, 0) in reads
            assert _first(frames, lambda m, n=n: m.arbitration_id == 0x580 + n) > hb or n == 1
        # 4. NMT start after the last SDO, then RPDO1 (controlword + set-point), then SYNC, then TPDO1s.
        last_sdo = max(i for i, c in enumerate(ids) if 0x580 < c < 0x680)
        starts = [i for i, m in enumerate(frames) if m.arbitration_id == 0 and m.data[0] == 0x01]
        assert [frames[i].data[1] for i in starts] == list(NODES) and starts[0] > last_sdo
        sync = ids.index(0x080)
        assert sync > starts[-1] and frames[sync].dlc == 0
        rpdos = [i for i in range(starts[-1], sync) if 0x200 < ids[i] < 0x280]
        assert [ids[i] for i in rpdos] == [0x200 + n for n in NODES]
        assert all(frames[i].dlc == 6 for i in rpdos)
        tpdos = [m for m in frames[sync:] if 0x180 < m.arbitration_id < 0x200]
        assert sorted(m.arbitration_id for m in tpdos) == [0x180 + n for n in NODES]
        assert all(m.dlc == 8 for m in tpdos)
        velocities = [m for m in frames[sync:] if 0x380 < m.arbitration_id < 0x400]
        assert sorted(m.arbitration_id for m in velocities) == [0x380 + n for n in NODES]
        assert all(m.dlc == 4 for m in velocities)
        # The drives report what start-up read.
        assert [d.mode for d in arm.drive_info] == [7] * 5
        assert arm.drive_info[0].vendor_id == 0x9A and arm.drive_info[0].rated_current_ma == 5000
        assert arm.drive_info[2].supported_modes == 0x6D
        # 5. Drive heartbeats in OPERATIONAL (0x05) within 2 producer periods; SYNC at the loop rate.
        for _ in range(5):
            arm.command(arm.read().q_rad)
        later = _drain_for(observer, 0.25)
        beats = {m.arbitration_id: bytes(m.data) for m in later if 0x700 < m.arbitration_id < 0x77F}
        assert beats == {0x700 + n: b"\x05" for n in NODES}
        assert sum(1 for m in later if m.arbitration_id == 0x080) == 5
    finally:
        arm.close()
    # Close: shutdown controlword, then NMT pre-operational for each node.
    tail = _drain(observer)
    pre = [bytes(m.data) for m in tail if m.arbitration_id == 0]
    assert pre == [bytes([0x80, n]) for n in NODES]


def _drain_for(bus: can.BusABC, seconds: float) -> list[can.Message]:
    import time

    out, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None:
            out.append(msg)
    return out


def test_log_and_replay_decoder(tmp_path: Path, capsys: pytest.CaptureFixture[str], bench: object) -> None:
    desc, chan, _observer, _emu = bench  # type: ignore[misc]
    log = tmp_path / "traffic.asc"
    arm = open_elmo_arm("virtual", chan, node_ids=NODES, description=desc, log_path=str(log))
    try:
        arm.enable()  # returns at once: the walk to operation enabled runs in the ticks
        q = arm.read().q_rad
        for _ in range(3):
            arm.read()
            arm.command(q)
        assert arm.read().enabled
        arm.command(q)
        arm.read()
    finally:
        arm.close()
    assert replay.main([str(log)]) == 0
    out = capsys.readouterr().out
    assert "NMT reset communication -> node 3" in out
    assert "node 3 boot-up" in out
    assert "node 2 SDO read reply 0x6502sub0 (supported drive modes) = 0x6D" in out
    assert "node 4 SDO write 0x1A00sub2 (TPDO1 mapping) = 0x60640020" in out
    assert "node 5 SDO write ack 0x1016sub1 (consumer heartbeat)" in out
    assert "NMT start -> node 1" in out
    assert "SYNC" in out
    assert "node 1 RPDO1 controlword 0x001F" in out  # enable operation + IP enable bit
    assert "node 5 TPDO1 statusword 0x1237 (operation enabled)" in out
    assert re.search(r"node 3 TPDO3 velocity -?\d+ counts/s", out)
    assert "node 2 heartbeat operational" in out or "NMT enter pre-operational -> node 2" in out
    assert "77F [1] 05                console heartbeat (node 127) operational" in out
    assert replay.main(["--node", "3", "--limit", "4", str(log)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and all(" node 3 " in line or "-> node 3" in line for line in lines)
    assert replay.main([str(tmp_path / "missing.asc")]) == 2


def test_read_reports_start_pose(bench: object) -> None:
    desc, chan, _observer, _emu = bench  # type: ignore[misc]
    arm = open_elmo_arm("virtual", chan, node_ids=NODES, description=desc)
    try:
        s = arm.read()
        assert np.allclose(s.q_rad, desc.home_q_rad, atol=2e-6)
        assert not s.enabled and not s.stopped and s.faults == () and s.wrench is None
        assert s.t_s == pytest.approx(0.004)
    finally:
        arm.close()
