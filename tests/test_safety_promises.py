"""Every fault and refusal of the README's safety model, driven in-process through the real controller and
loop: the arm stops, the fault is shown with its code and message, nothing moves for N ticks (neither the
set-points sent nor the measured joints), enable is refused until an explicit reset, and reset never enables.

The arm is a real backend (``SimArm``, or the Elmo driver over the emulated drives on a virtual CAN bus)
seen through ``Probe``, a wire the test can break: an encoder offset, a NaN reading, a frozen driver. Faults
that only a broken controller can produce (a set-point beyond a joint limit, too fast, NaN) come from
``Buggy``, the real controller whose output the test corrupts.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from controller import Controller, ControllerConfig
from controller.commands import ArmCommand
from controller.commands import CommandRefused as Refused
from controller.kinematics import ArmModel
from controller.types import ControlRequest, Gains, ModeCommand, Snapshot, Step
from hardware.base import Arm, ArmState
from hardware.description import ArmDescription, workpartner_description
from hardware.elmo import open_can_sim
from hardware.sim import SimArm
from hardware.world import ExternalForce
from server.control.loop import ControlLoop

#: Ticks the safe state is watched for (and that reset is watched not to enable).
HOLD_TICKS = 200
STOPPED = r"enable refused: the arm is stopped; reset first"


class Probe:
    """``arm`` behind a wire that the test can break; records every set-point sent to it."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        self.sent: list[np.ndarray] = []
        self.offset_rad: np.ndarray | None = None  # added to the encoder reading
        self.nan_field: str | None = None  # this ArmState field reads NaN
        self.frozen: ArmState | None = None  # read() returns this (a hung driver)
        self.on_command: Callable[[], None] | None = None

    @property
    def description(self) -> ArmDescription:
        return self.arm.description

    def freeze(self) -> None:
        self.frozen = self.arm.read()

    def read(self) -> ArmState:
        if self.frozen is not None:
            return self.frozen
        s = self.arm.read()
        if self.offset_rad is not None:
            s = dataclasses.replace(s, q_rad=s.q_rad + self.offset_rad)
        if self.nan_field is not None:
            bad = np.array(getattr(s, self.nan_field), dtype=float)
            bad[0] = math.nan
            s = dataclasses.replace(s, **{self.nan_field: bad})
        return s

    def command(self, q_rad: np.ndarray) -> None:
        self.sent.append(np.array(q_rad))
        if self.on_command is not None:
            self.on_command()
        self.arm.command(q_rad)

    def enable(self) -> None:
        self.arm.enable()

    def disable(self) -> None:
        self.arm.disable()

    def stop(self) -> None:
        self.arm.stop()

    def reset(self) -> None:
        self.arm.reset()

    def close(self) -> None:
        self.arm.close()


class Buggy:
    """The real controller with its set-point passed through ``corrupt`` (None: untouched)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.corrupt: Callable[[np.ndarray], np.ndarray] | None = None

    def step(self, state: ArmState, request: ControlRequest | None, dt_s: float) -> Step:
        step = self.inner.step(state, request, dt_s)
        if self.corrupt is None:
            return step
        return dataclasses.replace(step, q_cmd_rad=self.corrupt(np.array(step.q_cmd_rad)))

    def reset(self) -> None:
        self.inner.reset()

    @property
    def mode(self) -> ModeCommand:
        return self.inner.mode

    @property
    def gains(self) -> Gains:
        return self.inner.gains

    def __getattr__(self, name: str) -> Any:  # the rest of ControllerLike: the real controller's
        return getattr(self.inner, name)


class FakeClock:
    def __init__(self) -> None:
        self.t = 10.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


@dataclasses.dataclass
class Setup:
    loop: ControlLoop
    probe: Probe
    ctrl: Buggy
    clock: FakeClock | None = None

    def tick(self, n: int = 1) -> Snapshot:
        snap = None
        for _ in range(n):
            snap = self.loop.tick()
            if self.clock is not None:  # the paced thread's next deadline, one period after this tick started
                self.clock.t = max(self.clock.t, self.loop._last_start + self.loop.period_s)  # type: ignore[operator]
        assert snap is not None
        return snap

    def action(self, name: str) -> BaseException | None:
        fut = self.loop.submit(ArmCommand(name))  # type: ignore[arg-type]
        self.tick()
        return fut.exception(timeout=0)


def make(
    arm: Arm | None = None, *, rate_hz: float = 1000.0, paced: bool = False, mode: str = "hold", **loop_kw: object
) -> Setup:
    arm = arm if arm is not None else SimArm(workpartner_description(), control_period_s=1.0 / rate_hz)
    probe = Probe(arm)
    ctrl = Buggy(Controller(ArmModel.from_description(arm.description), ControllerConfig()))
    clock = FakeClock() if paced else None
    kw: dict[str, object] = {"clock": clock, "sleep": clock.sleep} if clock is not None else {}
    loop = ControlLoop(probe, ctrl, rate_hz=rate_hz, backend="test", paced=paced, **kw, **loop_kw)  # type: ignore[arg-type]
    s = Setup(loop, probe, ctrl, clock)
    assert s.action("enable") is None
    loop.submit(ControlRequest(mode=ModeCommand(mode)))  # type: ignore[arg-type]
    snap = s.tick(100)
    assert snap.enabled and not snap.faults and not snap.stopped, snap.faults
    return s


@pytest.fixture
def sim() -> Iterator[Setup]:
    s = make()
    yield s
    s.probe.close()


def codes(snap: Snapshot) -> list[str]:
    return [f.code for f in snap.faults]


def assert_safe_state(s: Setup, code: str, message: str, settle_ticks: int = 150, atol_rad: float = 0.0) -> None:
    """The fault ``code`` is shown with a message matching ``message`` (whole); stopped and disabled; after
    ``settle_ticks`` (a quick stop comes to rest) nothing moves for HOLD_TICKS, the fault stays latched, and
    enable is refused."""
    snap = s.loop.latest()
    assert snap is not None
    fault = next((f for f in snap.faults if f.code == code), None)
    assert fault is not None, f"no {code!r} in {snap.faults}"
    assert re.fullmatch(message, fault.message), fault.message
    assert snap.stopped and not snap.enabled
    s.tick(settle_ticks)
    q0 = s.probe.arm.read().q_rad.copy()  # the joints themselves, past any broken reading
    n0 = len(s.probe.sent)
    for _ in range(HOLD_TICKS):
        snap = s.tick()
        assert code in codes(snap) and snap.stopped and not snap.enabled
        np.testing.assert_allclose(s.probe.arm.read().q_rad, q0, rtol=0, atol=atol_rad)
    sent = np.array(s.probe.sent[n0:])
    assert sent.shape[0] == HOLD_TICKS and np.all(np.isfinite(sent))
    np.testing.assert_allclose(sent, np.broadcast_to(sent[0], sent.shape), rtol=0, atol=atol_rad)  # one hold pose
    err = s.action("enable")
    assert isinstance(err, Refused) and re.fullmatch(STOPPED, str(err)), err
    assert not s.loop.latest().enabled  # type: ignore[union-attr]


def assert_reset_clears_and_never_enables(s: Setup, atol_rad: float = 0.0) -> None:
    """An explicit reset (the cause gone) clears the fault and the stop; the arm stays disabled and still;
    a later enable works again (so it was the latch that held it)."""
    assert s.action("reset") is None
    snap = s.tick()
    q0 = snap.arm.q_rad.copy()
    for _ in range(HOLD_TICKS):
        snap = s.tick()
        assert snap.faults == () and snap.stopped is False and not snap.enabled, snap.faults
    np.testing.assert_allclose(snap.arm.q_rad, q0, rtol=0, atol=atol_rad)
    assert s.action("enable") is None
    assert s.tick(5).enabled


# --- controller faults ------------------------------------------------------------------------------------


def test_force_over_the_limit(sim: Setup) -> None:
    t = sim.loop.latest().t_s  # type: ignore[union-attr]
    sim.probe.arm.set_world(ExternalForce((0.0, 0.0, -200.0), start_s=t, duration_s=0.2))  # type: ignore[attr-defined]
    sim.tick(100)
    assert_safe_state(sim, "force_limit", r"force 1[5-9]\d\.\d N over the limit 150 N")
    assert_reset_clears_and_never_enables(sim)


def test_a_contact_on_the_forearm(sim: Setup) -> None:
    """Whole-arm contact (issue 23): a 40 N push on the forearm, off the hand, for 0.2 s."""
    sim.tick(300)  # the drives settle, the observer and the detector watch
    t = sim.loop.latest().t_s  # type: ignore[union-attr]
    push = ExternalForce((0.0, 0.0, -40.0), start_s=t, duration_s=0.2, link="link3", point_m=(0.25, 0.0, 0.0))
    sim.probe.arm.set_world(push)  # type: ignore[attr-defined]
    sim.tick(250)
    assert_safe_state(sim, "collision", r"collision on link3 \(estimated\): residual .*\d N m \(threshold .*\)")
    assert_reset_clears_and_never_enables(sim)


def test_measured_joint_beyond_its_limit() -> None:
    """An encoder reading 0.02 rad past shoulder_pitch's hard limit: the controller latches joint_limit (its
    tolerance is 0.01 rad), then tracks the measured pose, which the loop's guard refuses as a set-point."""
    desc = workpartner_description()
    q0 = np.array(desc.home_q_rad)
    q_max = desc.joints[1].q_max_rad
    q0[1] = q_max - 0.006
    s = make(SimArm(desc, control_period_s=0.001, q0_rad=q0))
    try:
        s.probe.offset_rad = np.array([0.0, 0.026, 0.0, 0.0, 0.0])  # reads q_max + 0.02
        snap = s.tick()
        assert codes(snap)[:1] == ["joint_limit"], snap.faults
        lim = rf"joint 1 at {q_max + 0.02:.4f} rad outside its limits \[{-q_max:.4f}, {q_max:.4f}\] rad"
        assert_safe_state(s, "joint_limit", lim)
        s.probe.offset_rad = None
        assert_reset_clears_and_never_enables(s)
    finally:
        s.probe.close()


def test_ik_failure_is_a_refused_set_point_with_its_reason() -> None:
    """Follow, pushed down and back until shoulder_pitch meets its limit margin: IK cannot reach the next
    set-point, so it is refused with the reason and the previous one kept; while the push goes on the set-point
    and the joints stay put (no fault: the push is simply refused); the opposite push moves the arm again."""
    s = make(mode="follow")
    try:
        t = s.loop.latest().t_s  # type: ignore[union-attr]
        s.probe.arm.set_world(ExternalForce((-10.0, 0.0, -20.0), start_s=t))  # type: ignore[attr-defined]
        for _ in range(5000):
            snap = s.tick()
            if any(n.startswith("IK failed") for n in snap.step.notes):
                break
        else:
            pytest.fail("IK never refused a set-point")
        note = next(n for n in snap.step.notes if n.startswith("IK failed"))
        reason = r"IK failed \(stalled: out of reach or blocked by a joint limit \(residual [\d.e+-]+ m\)\)"
        assert re.fullmatch(reason + r": kept the previous set-point", note), note
        assert snap.step.q_cmd_rad[1] == pytest.approx(snap.arm.q_rad[1], abs=2e-3)
        assert snap.step.q_cmd_rad[1] > workpartner_description().joints[1].q_max_rad - 0.021  # at the margin
        sp0, q_cmd0 = snap.step.setpoint_m.copy(), snap.step.q_cmd_rad.copy()
        refused = 0
        for _ in range(500):  # 0.5 s of a 22 N push: unrefused, follow would move the hand by centimetres
            snap = s.tick()
            refused += any(n.startswith("IK failed") for n in snap.step.notes)
            assert snap.enabled and not snap.faults
        assert refused >= 450, refused
        assert np.max(np.abs(snap.step.setpoint_m - sp0)) < 1e-4
        assert np.max(np.abs(snap.step.q_cmd_rad - q_cmd0)) < 1e-3
        s.probe.arm.set_world(ExternalForce((10.0, 0.0, 20.0), start_s=snap.t_s))  # type: ignore[attr-defined]
        back = s.tick(300)
        assert np.linalg.norm(back.step.setpoint_m - sp0) > 0.01, "the refusal is not a latch"
    finally:
        s.probe.close()


# --- the loop's guard ------------------------------------------------------------------------------------


def test_guard_refuses_a_set_point_beyond_a_joint_limit(sim: Setup) -> None:
    q_max = sim.probe.description.joints[2].q_max_rad

    def beyond(q: np.ndarray) -> np.ndarray:
        q[2] = q_max + 0.005
        return q

    sim.ctrl.corrupt = beyond
    sim.tick()
    assert_safe_state(sim, "guard_joint_limit", rf"set-point of elbow outside its limits: {q_max + 0.005:.4f} rad")
    assert all(q[2] <= q_max for q in sim.probe.sent), "the bad set-point never reached the drives"
    sim.ctrl.corrupt = None
    assert_reset_clears_and_never_enables(sim)


def test_guard_refuses_a_set_point_too_fast(sim: Setup) -> None:
    def jump(q: np.ndarray) -> np.ndarray:
        q[0] += 0.01  # 10 rad/s at 1 kHz; the limit is 1.5 x 0.88 rad/s
        return q

    sim.ctrl.corrupt = jump
    sent_before = len(sim.probe.sent)
    sim.tick()
    assert_safe_state(sim, "guard_speed", r"set-point of shoulder_yaw moves at 10\.\d{3} rad/s")
    q_sent = np.array(sim.probe.sent[sent_before:])
    assert np.max(np.abs(np.diff(q_sent[:, 0]))) < 1e-3, "the jump never reached the drives"
    sim.ctrl.corrupt = None
    assert_reset_clears_and_never_enables(sim)


def test_guard_refuses_a_non_finite_set_point(sim: Setup) -> None:
    def nan(q: np.ndarray) -> np.ndarray:
        q[3] = math.nan
        return q

    sim.ctrl.corrupt = nan
    sim.tick()
    assert_safe_state(sim, "guard_nonfinite", r"controller produced a non-finite or ill-shaped set-point")
    sim.ctrl.corrupt = None
    assert_reset_clears_and_never_enables(sim)


@pytest.mark.parametrize("field", ["q_rad", "dq_rad_s", "current_a", "wrench"])
def test_a_non_finite_reading_never_reaches_the_controller(sim: Setup, field: str) -> None:
    sim.probe.nan_field = field
    sim.tick()
    assert_safe_state(sim, "bad_state", rf"arm reported non-finite {field}")
    assert np.all(np.isfinite(sim.loop.latest().step.q_cmd_rad))  # type: ignore[union-attr]
    sim.probe.nan_field = None
    assert_reset_clears_and_never_enables(sim)


def test_a_frozen_arm_state_is_stale(sim: Setup) -> None:
    """The arm's time stops advancing while enabled (a hung driver): 50 ticks later the loop faults."""
    sim.probe.freeze()  # the first tick still gets this state as new, the next 50 see it again
    for k in range(1, 51):
        assert sim.tick().faults == (), k
    sim.tick()
    sim.probe.frozen = None
    assert_safe_state(sim, "stale_state", r"arm time did not advance for 50 ticks")
    assert_reset_clears_and_never_enables(sim)


def test_a_stalled_loop_trips_the_watchdog() -> None:
    s = make(paced=True)
    try:
        assert s.loop.watchdog_s == 0.25
        assert s.clock is not None
        s.clock.t += 0.3
        s.tick()
        assert_safe_state(s, "watchdog", r"loop stalled: 30\d\.\d ms between ticks")
        assert_reset_clears_and_never_enables(s)
    finally:
        s.probe.close()


def test_sustained_overruns_fault() -> None:
    s = make(paced=True)
    try:
        clock = s.clock
        assert clock is not None

        def slow() -> None:
            clock.t += 0.0015  # a bus exchange that takes 1.5 ms of a 1 ms period

        s.probe.on_command = slow
        for k in range(1, 100):
            assert s.tick().faults == (), k
        s.tick()
        s.probe.on_command = None
        assert_safe_state(s, "overrun", r"100 consecutive ticks overran the period")
        assert_reset_clears_and_never_enables(s)
    finally:
        s.probe.close()


# --- drive faults over CAN (the emulated Elmo drives on a virtual bus) --------------------------------------


@pytest.fixture
def can() -> Iterator[Setup]:
    s = make(open_can_sim(workpartner_description(), seed=4), rate_hz=250.0)
    yield s
    s.probe.close()


def test_drive_emergency_over_can(can: Setup) -> None:
    can.probe.arm.emulator.inject_emcy(3, code=0x7300, reason=0x08)  # type: ignore[attr-defined]
    snap = can.tick(2)  # within one tick (4 ms) of the frame
    assert "emcy" in codes(snap)
    emcy = r"node 3 \(elbow\): EMCY 0x083 error code 0x7300 .*"
    assert_safe_state(can, "emcy", emcy, settle_ticks=40, atol_rad=1e-6)
    assert_reset_clears_and_never_enables(can, atol_rad=1e-6)


def test_lost_drive_heartbeat_over_can(can: Setup) -> None:
    emu = can.probe.arm.emulator  # type: ignore[attr-defined]
    emu.stop_heartbeat(2)
    for _ in range(2000):
        if "heartbeat_lost" in codes(can.tick()):
            break
    hb = r"node 2 \(shoulder_pitch\): heartbeat 0x702 \(producer 0x1017 = 100 ms\) not received for \d+ ms"
    hb += r" \(> 3 periods\)"
    assert_safe_state(can, "heartbeat_lost", hb, settle_ticks=40, atol_rad=1e-6)
    assert can.action("reset") is None
    assert "heartbeat_lost" in codes(can.tick(5)), "reset does not clear a fault whose cause remains"
    emu.drives[2].node.nmt.start_heartbeat(100)
    can.tick(30)
    assert_reset_clears_and_never_enables(can, atol_rad=1e-6)
