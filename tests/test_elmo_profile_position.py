"""A drive that offers only profile position mode (0x6502 without IP): the driver picks PP, confirms it
from 0x6061, maps 0x607A, and moves the arm with the CiA 402 new-set-point handshake. Asserted on the
frames on the bus (the drive profile), not on the emulator's internals."""

from __future__ import annotations

import itertools
import struct

import can
import numpy as np

from hardware.description import simpartner_description
from hardware.elmo import open_can_sim
from hardware.elmo.cansim import new_channel_name


def _frames(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0)) is not None:
        out.append(m)
    return out


def test_profile_position_only_drive() -> None:
    chan = new_channel_name()
    observer = can.Bus(interface="virtual", channel=chan)
    arm = open_can_sim(simpartner_description(), channel=chan, profile_position_only=True)
    try:
        start = _frames(observer)
        # 0x6502 answered without bit 6 (IP); mode 1 written, 0x6061 read back as 1; no IP period written.
        replies = {
            (struct.unpack_from("<HB", m.data, 1), m.arbitration_id): int.from_bytes(m.data[4:8], "little")
            for m in start
            if 0x580 < m.arbitration_id < 0x600 and m.data[0] & 0xE0 == 0x40
        }
        for n in (1, 2):
            assert not replies[((0x6502, 0), 0x580 + n)] & 0x40
            assert replies[((0x6061, 0), 0x580 + n)] & 0xFF == 1
        writes = [
            (m.arbitration_id, *struct.unpack_from("<HB", m.data, 1), int.from_bytes(m.data[4:8], "little"))
            for m in start
            if 0x600 < m.arbitration_id < 0x680 and m.data[0] & 0xE0 == 0x20
        ]
        assert (0x601, 0x6060, 0, 1) in writes and (0x602, 0x6060, 0, 1) in writes
        assert (0x601, 0x1600, 2, 0x607A0020) in writes  # RPDO1 = controlword + target position
        assert not any(w[1] == 0x60C2 for w in writes)
        assert [d.mode for d in arm.drive_info] == [1, 1]

        arm.enable()  # returns at once; the drives walk to operation enabled in the next SYNCs
        q0 = arm.read().q_rad.copy()
        for _ in range(3):
            arm.command(q0)
        assert arm.read().enabled
        target = q0 + np.array([0.05, -0.04])
        _frames(observer)
        for k in range(1, 101):
            arm.read()
            arm.command(q0 + (target - q0) * k / 100)
        for _ in range(100):
            arm.read()
            arm.command(target)
        s = arm.read()
        assert s.enabled and s.faults == ()
        assert np.max(np.abs(s.q_rad - target)) < 2e-3, s.q_rad - target
        run = _frames(observer)
        cws = [struct.unpack_from("<H", m.data)[0] for m in run if m.arbitration_id == 0x201]
        sws = [struct.unpack_from("<H", m.data)[0] for m in run if m.arbitration_id == 0x181]
        # Enable operation + change set immediately, bit 4 (new set-point) toggling: one rising edge
        # per acknowledged set-point, and the drive acknowledges with statusword bit 12.
        assert all(cw & 0x2F == 0x2F for cw in cws)
        rising = sum(1 for a, b in itertools.pairwise(cws) if b & 0x10 and not a & 0x10)
        assert rising >= 90, rising
        assert sum(1 for sw in sws if sw & 0x1000) >= 90
        assert sws[-1] & 0x6F == 0x27 and sws[-1] & 0x0400  # operation enabled, target reached
    finally:
        arm.close()
        observer.shutdown()
