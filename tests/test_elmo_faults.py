"""Injected drive and bus faults reach their state, with a message naming node and object, within
the stated time; afterwards nothing moves until an explicit reset() and enable()."""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from hardware.base import ArmError, ArmState
from hardware.description import workpartner_description
from hardware.elmo import ElmoArm, open_can_sim, open_elmo_arm
from hardware.elmo.cansim import new_channel_name
from hardware.elmo.cia402 import State
from hardware.elmo.emulator import DriveEmulator
from hardware.sim import SimArm

PERIOD_S = 0.004
MOVE = np.array([0.03, -0.03, 0.03, 0.03, 0.05])


@pytest.fixture
def arm() -> Iterator[ElmoArm]:
    a = open_can_sim(workpartner_description(), seed=4)
    a.enable()
    yield a
    a.close()


def _tick(arm: ElmoArm, q: np.ndarray, n: int = 1) -> ArmState:
    for _ in range(n):
        arm.read()
        arm.command(q)
    return arm.read()


def _until(
    arm: ArmState | ElmoArm, q: np.ndarray, cond: Callable[[ArmState], bool], max_ticks: int
) -> tuple[int, ArmState]:
    """Tick until ``cond(state)``; returns (ticks taken, state); fails after ``max_ticks``."""
    assert isinstance(arm, ElmoArm)
    for k in range(1, max_ticks + 1):
        arm.command(q)
        s = arm.read()
        if cond(s):
            return k, s
    raise AssertionError(f"condition not reached within {max_ticks} ticks: faults {arm.read().faults}")


def _has(code: str) -> Callable[[ArmState], bool]:
    return lambda s: any(f.code == code for f in s.faults)


def _nothing_moves_until_reset_and_enable(arm: ElmoArm, recover: Callable[[], None] | None = None) -> None:
    """After the fault: set-points far away are ignored; reset() alone does not move; enable() + move does."""
    q_hold = _tick(arm, arm.read().q_rad, 40).q_rad.copy()  # let a quick stop come to rest
    s = _tick(arm, q_hold + MOVE, 50)
    assert np.max(np.abs(s.q_rad - q_hold)) < 1e-5, "moved while faulted"
    assert s.stopped and not s.enabled
    with pytest.raises(ArmError):
        arm.enable()
    if recover is not None:
        recover()
    arm.reset()
    s = _tick(arm, q_hold + MOVE, 50)
    assert s.faults == (), s.faults
    assert not s.enabled and not s.stopped
    assert np.max(np.abs(s.q_rad - q_hold)) < 1e-5, "moved after reset without enable"
    arm.enable()
    q0 = arm.read().q_rad.copy()
    for k in range(1, 101):
        _tick(arm, q0 + MOVE * k / 100)
    s = _tick(arm, q0 + MOVE, 100)
    assert s.enabled and s.faults == (), s.faults
    assert np.max(np.abs(s.q_rad - (q0 + MOVE))) < 2e-3, s.q_rad - (q0 + MOVE)


def test_emcy_faults_quick_stops_all_and_names_node_and_objects(arm: ElmoArm) -> None:
    q = arm.read().q_rad.copy()
    _tick(arm, q, 10)
    arm.emulator.inject_emcy(3, code=0x7300, reason=0x08)  # type: ignore[attr-defined]
    k, s = _until(arm, q, _has("emcy"), 3)
    assert k <= 2  # within one tick (4 ms) of the frame
    f = next(f for f in s.faults if f.code == "emcy")
    assert "node 3 (elbow)" in f.message and "0x083" in f.message and "0x7300" in f.message
    assert "sensor" in f.message
    assert s.stopped and not s.enabled
    emu = arm.emulator  # type: ignore[attr-defined]
    assert emu.drive_state(3) is State.FAULT
    # The others get the quick-stop controlword in RPDO1 with the next SYNC (state changes never block):
    # within two more ticks, counted on the bus, not on the clock.
    others = (1, 2, 4, 5)
    _until(arm, q, lambda _: all(emu.drive_state(n) is State.QUICK_STOP_ACTIVE for n in others), 2)
    assert emu.drive_state(3) is State.FAULT
    # 0x603F and 0x2081 are read afterwards (worker thread) and added to the message.
    deadline = time.monotonic() + 1.0
    while "0x2081" not in next(f for f in arm.read().faults if f.code == "emcy").message:
        assert time.monotonic() < deadline, arm.read().faults
        time.sleep(0.005)
    msg = next(f for f in arm.read().faults if f.code == "emcy").message
    assert "0x603F error code = 0x7300" in msg and "0x2081 sub5 motor fault reason = 0x00000008" in msg
    _nothing_moves_until_reset_and_enable(arm)
    assert emu.drive_state(3) is State.OPERATION_ENABLED


def test_heartbeat_lost_within_three_periods(arm: ElmoArm) -> None:
    q = arm.read().q_rad.copy()
    _tick(arm, q, 5)
    arm.emulator.stop_heartbeat(2)  # type: ignore[attr-defined]
    t0 = time.monotonic()
    starts: list[float] = []  # when each tick's command() began
    for _ in range(2000):
        starts.append(time.monotonic())
        arm.command(q)
        s = arm.read()
        if _has("heartbeat_lost")(s):
            break
    detected = time.monotonic()
    # The last heartbeat came up to one period (100 ms) before the injection; 3 periods later it is lost.
    assert detected - t0 >= 0.2, f"detected after {detected - t0:.3f} s"
    f = next(f for f in s.faults if f.code == "heartbeat_lost")
    assert "node 2 (shoulder_pitch)" in f.message and "0x702" in f.message and "0x1017" in f.message
    silent_ms = int(re.search(r"not received for (\d+) ms", f.message).group(1))  # type: ignore[union-attr]
    # Reported at the first check (every command() and read()) after 3 periods of silence: the check before
    # ran no earlier than the previous tick's command(), so the silence is 300 ms plus at most that span
    # (measured here, not assumed: an unpaced virtual-bus tick waits up to 50 ms, longer on a loaded machine).
    span_ms = 1000.0 * (detected - starts[-2])
    assert 300 <= silent_ms <= 300 + span_ms + 1, (f.message, span_ms)
    assert s.stopped and not s.enabled
    # reset while the heartbeat is still missing: the fault stays.
    arm.reset()
    assert _has("heartbeat_lost")(arm.read())
    emu = arm.emulator  # type: ignore[attr-defined]
    _nothing_moves_until_reset_and_enable(arm, recover=lambda: emu.drives[2].node.nmt.start_heartbeat(100))


def test_missing_tpdo_two_cycles_is_stale(arm: ElmoArm) -> None:
    q = arm.read().q_rad.copy()
    _tick(arm, q, 5)
    arm.emulator.drop_tpdo(5, -1)  # type: ignore[attr-defined]
    k, s = _until(arm, q, _has("stale_data"), 5)
    assert k <= 2, k  # two SYNCs unanswered: reported by the read() after the second one
    f = next(f for f in s.faults if f.code == "stale_data")
    assert "node 5 (wrist_roll)" in f.message and "0x185" in f.message and "missing for 2 SYNC cycles" in f.message
    assert s.stopped and not s.enabled
    emu = arm.emulator  # type: ignore[attr-defined]
    _nothing_moves_until_reset_and_enable(arm, recover=lambda: emu.drop_tpdo(5, 0))


def test_bus_off_is_a_bus_fault(arm: ElmoArm) -> None:
    q = arm.read().q_rad.copy()
    _tick(arm, q, 5)
    emu = arm.emulator  # type: ignore[attr-defined]
    emu.bus_off()
    _k, s = _until(arm, q, _has("bus_error"), 3)
    f = next(f for f in s.faults if f.code == "bus_error")
    assert "bus-off" in f.message and "error frame" in f.message
    assert s.stopped and not s.enabled
    _tick(arm, q, 3)
    assert _has("stale_data")(arm.read())  # the silent drives
    _nothing_moves_until_reset_and_enable(arm, recover=emu.recover_bus)


def _emulator(**inject: object) -> tuple[DriveEmulator, str]:
    desc = workpartner_description()
    chan = new_channel_name()
    return DriveEmulator(desc, SimArm(desc, control_period_s=PERIOD_S), chan), chan


def test_sdo_abort_at_startup_fails_readably_and_enables_nothing() -> None:
    emu, chan = _emulator()
    try:
        emu.abort_sdo(4, 0x1A00, 2)
        t0 = time.monotonic()
        with pytest.raises(ArmError) as err:
            open_elmo_arm("virtual", chan)
        assert time.monotonic() - t0 < 1.0
        msg = str(err.value)
        assert "node 4 (wrist_pitch)" in msg and "0x1A00 sub2" in msg and "TPDO1 mapping" in msg
        assert "0x08000020" in msg or "stored" in msg
        assert all(emu.drive_state(n) is State.SWITCH_ON_DISABLED for n in range(1, 6))
        assert not emu.sim.read().enabled
        assert emu.sync_count == 0  # no SYNC ever sent
        assert all(not d.operational for d in emu.drives.values())
    finally:
        emu.close()


def test_sdo_timeout_at_startup_fails_readably() -> None:
    emu, chan = _emulator()
    try:
        emu.timeout_sdo(2)
        t0 = time.monotonic()
        with pytest.raises(ArmError) as err:
            open_elmo_arm("virtual", chan, sdo_timeout_s=0.1)
        assert time.monotonic() - t0 < 1.0
        msg = str(err.value)
        assert "node 2 (shoulder_pitch)" in msg and "0x1018 sub1 (identity)" in msg and "No SDO response" in msg
        assert all(emu.drive_state(n) is State.SWITCH_ON_DISABLED for n in range(1, 6))
        assert emu.sync_count == 0
    finally:
        emu.close()


def test_missing_drive_fails_boot_wait() -> None:
    emu, chan = _emulator()
    try:
        with pytest.raises(ArmError, match=r"node 6 \(wrist_roll\): no boot-up frame \(0x706\) within 0.2 s"):
            open_elmo_arm("virtual", chan, node_ids=(1, 2, 3, 4, 6), boot_timeout_s=0.2)
    finally:
        emu.close()
