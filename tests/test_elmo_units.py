"""Units of the Elmo backend: counts <-> rad, per-mille <-> A, for every joint, both directions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hardware.description import JointSpec, simpartner_description, workpartner_description
from hardware.elmo import cia402
from hardware.elmo.objects import frame_bits_worst_case
from hardware.elmo.units import JointUnits


def _all_joints() -> list[JointSpec]:
    joints = [*workpartner_description().joints, *simpartner_description().joints]
    flipped = [replace(j, direction=-1, zero_offset_counts=-123_457 + 1000 * k) for k, j in enumerate(joints)]
    return joints + flipped


@pytest.mark.parametrize("joint", _all_joints(), ids=lambda j: f"{j.name}{'-neg' if j.direction < 0 else ''}")
def test_position_round_trip_every_joint(joint: JointSpec) -> None:
    u = JointUnits.from_joint(joint)
    assert u.counts_per_rad == pytest.approx(joint.encoder_counts_per_motor_rev * joint.gear_ratio / (2 * math.pi))
    for q in np.linspace(joint.q_min_rad, joint.q_max_rad, 9):
        c = u.rad_to_counts(float(q))
        # Quantisation: half a count.
        assert abs(u.counts_to_rad(c) - q) <= 0.5 / u.counts_per_rad + 1e-15
        assert u.rad_to_counts(u.counts_to_rad(c)) == c
    # Direction: positive joint motion changes the counts with the sign of ``direction``.
    dc = u.rad_to_counts(0.1) - u.rad_to_counts(0.0)
    assert dc == pytest.approx(joint.direction * 0.1 * u.counts_per_rad, abs=1)
    assert u.rad_to_counts(0.0) == joint.zero_offset_counts


@pytest.mark.parametrize("joint", _all_joints(), ids=lambda j: f"{j.name}{'-neg' if j.direction < 0 else ''}")
def test_velocity_round_trip_every_joint(joint: JointSpec) -> None:
    u = JointUnits.from_joint(joint)
    for dq in (-0.7, -1e-4, 0.0, 3e-6, 0.25):
        c = u.rad_s_to_counts_s(dq)
        assert abs(u.counts_s_to_rad_s(c) - dq) <= 0.5 / joint.counts_per_rad + 1e-15  # half a count per second
    assert u.rad_s_to_counts_s(1.0) == round(joint.direction * joint.counts_per_rad)  # no offset in a velocity
    assert u.rad_s_to_counts_s(1e9 * joint.direction) == 2**31 - 1  # saturated


@pytest.mark.parametrize("joint", _all_joints(), ids=lambda j: f"{j.name}{'-neg' if j.direction < 0 else ''}")
def test_current_round_trip_every_joint(joint: JointSpec) -> None:
    u = JointUnits.from_joint(joint)
    assert u.rated_current_ma == 5000
    # 0x6078 = 100 per-mille of 5000 mA = 0.5 A, signed by direction on the joint side.
    assert u.permille_to_a(100) == pytest.approx(0.5 * joint.direction)
    assert u.permille_to_a(-1000) == pytest.approx(-5.0 * joint.direction)
    for amps in (-7.3, -1.234, 0.0, 0.0049, 2.5, 9.99):
        raw = u.a_to_permille(amps)
        assert abs(u.permille_to_a(raw) - amps) <= 0.5 * 5000 / 1e6 + 1e-12  # half an LSB (2.5 mA)
        assert u.a_to_permille(u.permille_to_a(raw)) == raw


def test_known_numbers_shoulder() -> None:
    j = replace(workpartner_description().joints[1], direction=-1, zero_offset_counts=1000)
    u = JointUnits.from_joint(j, rated_current_ma=3200)
    # 2000 counts/rev x 2272.4 / 2 pi = 723 327.4 counts/rad.
    assert u.counts_per_rad == pytest.approx(723_327.4, abs=0.1)
    assert u.rad_to_counts(0.1) == 1000 - 72_333
    assert u.counts_to_rad(1000 - 723_327) == pytest.approx(1.0, abs=1e-6)
    # Rated current read from 0x6075 (3200 mA): 250 per-mille = 0.8 A (motor side), -0.8 A joint side.
    assert u.permille_to_a(250) == pytest.approx(-0.8)
    assert u.a_to_permille(-0.8) == 250


def test_saturation_and_bad_parameters() -> None:
    u = JointUnits("j", 1e6, 1, 0, 5000)
    assert u.rad_to_counts(1e6) == 2**31 - 1
    assert u.rad_to_counts(-1e6) == -(2**31)
    assert u.a_to_permille(1e6) == 2**15 - 1
    with pytest.raises(ValueError, match="direction"):
        JointUnits("j", 1e6, 0, 0, 5000)
    with pytest.raises(ValueError, match="counts_per_rad"):
        JointUnits("j", -1.0, 1, 0, 5000)
    with pytest.raises(ValueError, match="rated_current_ma"):
        JointUnits("j", 1e6, 1, 0, 0)


def test_statusword_decoding_and_controlword_rules() -> None:
    S, G = cia402.State, cia402.Goal
    assert cia402.decode(0x0250) is S.SWITCH_ON_DISABLED
    assert cia402.decode(0x0231) is S.READY
    assert cia402.decode(0x0233) is S.SWITCHED_ON
    assert cia402.decode(0x1237) is S.OPERATION_ENABLED
    assert cia402.decode(0x0217) is S.QUICK_STOP_ACTIVE
    assert cia402.decode(0x021F) is S.FAULT_REACTION
    assert cia402.decode(0x0218) is S.FAULT
    # Walk to enabled: 0x06, 0x07, 0x0F.
    assert [cia402.next_controlword(s, G.ENABLED) for s in (S.SWITCH_ON_DISABLED, S.READY, S.SWITCHED_ON)] == [
        0x06,
        0x07,
        0x0F,
    ]
    # Never out of FAULT or QUICK STOP toward operation by itself (no bit 7, no enable).
    for goal in G:
        assert cia402.next_controlword(S.FAULT, goal) == 0x00
        assert cia402.next_controlword(S.QUICK_STOP_ACTIVE, goal) in (0x00, 0x02)
    assert cia402.next_controlword(S.OPERATION_ENABLED, G.DISABLED) == 0x07
    assert cia402.next_controlword(S.OPERATION_ENABLED, G.QUICK_STOP) == 0x02


def test_worst_case_frame_bits() -> None:
    assert [frame_bits_worst_case(n) for n in (0, 1, 6, 8)] == [55, 65, 115, 135]


def test_negative_directions_and_offsets_end_to_end_over_the_bus() -> None:
    """Joints with direction -1 and zero offsets: the counts on the bus are zero + dir * q * counts/rad, and
    the driver's q and current match the simulated arm's own (within one count / one per-mille LSB)."""
    import struct

    import can

    from hardware.description import ArmDescription
    from hardware.elmo import open_can_sim
    from hardware.elmo.cansim import new_channel_name

    base = workpartner_description()
    joints = tuple(
        replace(j, direction=-1 if k % 2 == 0 else 1, zero_offset_counts=(k - 2) * 1_000_003)
        for k, j in enumerate(base.joints)
    )
    desc = ArmDescription(
        base.name, joints, base.gravity_m_s2, base.home_q_rad, base.task_axes, base.tool, base.max_reach_m
    )
    chan = new_channel_name()
    observer = can.Bus(interface="virtual", channel=chan)
    arm = open_can_sim(desc, channel=chan, seed=7)
    try:
        arm.enable()
        q0 = arm.read().q_rad.copy()
        target = q0 + np.array([0.02, -0.02, 0.03, -0.03, 0.04])
        for k in range(1, 51):
            arm.read()
            arm.command(q0 + (target - q0) * k / 50)
        for _ in range(50):
            arm.read()
            arm.command(target)
        s = arm.read()
        truth = arm.emulator.sim.read()  # type: ignore[attr-defined]
        cpr = np.array([j.counts_per_rad for j in joints])
        assert np.all(np.abs(s.q_rad - truth.q_rad) <= 0.5 / cpr + 1e-12)
        assert np.all(np.abs(s.current_a - truth.current_a) <= 2.5e-3 + 1e-12)
        assert np.max(np.abs(s.q_rad - target)) < 2e-3
        last = {}
        while (m := observer.recv(timeout=0)) is not None:
            if 0x180 < m.arbitration_id < 0x186:
                last[m.arbitration_id - 0x180] = struct.unpack("<Hih", m.data)
        for n, j in enumerate(joints, 1):
            counts = j.zero_offset_counts + j.direction * truth.q_rad[n - 1] * j.counts_per_rad
            assert abs(last[n][1] - counts) <= 0.5 + 1e-6
            assert last[n][2] == round(j.direction * truth.current_a[n - 1] * 1000 / 5.0)
    finally:
        arm.close()
        observer.shutdown()
