"""The exact words and values of the safety code that mutation testing (``make mutate``) found unchecked:
the token and lock refusals an operator reads, the loop's fault records, and the hold step it publishes
when it refuses the controller's output."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from controller import Controller
from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from hardware.base import ArmState, frozen_array
from hardware.description import workpartner_description
from hardware.sim import SimArm
from server.console.auth import ControlLock, TokenCheck, bearer_token, generate_token
from server.control.guard import SetpointGuard
from server.control.loop import ControlLoop
from server.errors import LockConflict, Unauthorized, WrongToken

# --- the operator token ----------------------------------------------------------------------------------


def test_token_check_refusals_read_exactly() -> None:
    with pytest.raises(ValueError, match=r"^token must be at least 8 characters$"):
        TokenCheck("1234567")
    check = TokenCheck("12345678")  # 8 characters is enough
    check.check("12345678")
    for missing in (None, ""):
        with pytest.raises(Unauthorized) as err:
            check.check(missing)
        assert str(err.value) == "missing operator token: send Authorization: Bearer <token>"
    with pytest.raises(WrongToken) as wrong:
        check.check("12345679")
    assert str(wrong.value) == "wrong operator token" and wrong.value.status == 401


def test_generated_tokens_carry_32_random_bytes() -> None:
    tokens = {generate_token() for _ in range(20)}
    assert len(tokens) == 20
    assert all(re.fullmatch(r"[A-Za-z0-9_-]{43}", t) for t in tokens)  # 32 bytes, URL-safe base64


def test_bearer_parsing() -> None:
    assert bearer_token("Bearer abc") == "abc" and bearer_token("BEARER abc") == "abc"
    assert bearer_token("Bearer  abc ") == "abc"
    for bad in (None, "", "Bearer", "Bearer   ", "Basic abc", "abc"):
        assert bearer_token(bad) is None, bad


# --- the control lock ------------------------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lock_timeout_must_be_positive() -> None:
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError) as err:
            ControlLock(bad)
        assert str(err.value) == f"timeout_s must be > 0, got {bad!r}"
    assert ControlLock(0.5).timeout_s == 0.5  # under a second is allowed
    assert ControlLock().timeout_s == 5.0  # README: the lock falls back after 5 s without a request


def test_lock_refusals_name_the_holder_exactly() -> None:
    clock = Clock()
    lock = ControlLock(5.0, clock=clock)
    assert (lock.status().held, lock.status().owner) == (False, None)
    with pytest.raises(LockConflict) as err:
        lock.check("anything")
    assert str(err.value) == "control lock not held: POST /api/control/acquire first"
    lease, displaced = lock.acquire("alice")
    assert displaced is None and lease.owner == "alice" and lease.since_s == 100.0
    assert re.fullmatch(r"[A-Za-z0-9_-]{22}", lease.id)  # 16 random bytes
    assert (lock.status().held, lock.status().owner) == (True, "alice")
    clock.t = 101.5
    with pytest.raises(LockConflict) as err:
        lock.acquire("bob")
    assert str(err.value) == "control lock held by 'alice' since 1.5 s; send {\"force\": true} to take it over"
    for wrong in (None, "", lease.id + "x"):
        with pytest.raises(LockConflict) as err:
            lock.check(wrong)
        assert str(err.value) == "control lock held by 'alice': send its lease in X-Control-Lease"
    taken, old = lock.acquire("bob", force=True)
    assert old == lease and taken.owner == "bob" and taken.id != lease.id
    with pytest.raises(LockConflict, match="'bob'"):
        lock.release(lease.id)  # the displaced lease cannot release the new holder
    assert lock.release(taken.id) == taken and not lock.status().held


def test_lease_timer_refreshes_on_use_only_and_expires_strictly_after_the_timeout() -> None:
    clock = Clock()
    lock = ControlLock(5.0, clock=clock)
    lease, _ = lock.acquire("a")
    clock.t = 104.0
    assert lock.check(lease.id, refresh=False) == lease  # a look that does not count as activity
    clock.t = 105.0
    assert lock.expire() is None  # exactly the timeout: not yet
    clock.t = 104.0
    lock.check(lease.id)  # activity at 104
    clock.t = 109.0
    assert lock.expire() is None
    clock.t = 109.01
    assert lock.expire() == lease and not lock.status().held
    assert lock.expire() is None


# --- the loop's faults and its hold step -----------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 10.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def _paced_loop() -> tuple[ControlLoop, SimArm, FakeClock]:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    clock = FakeClock()
    loop = ControlLoop(
        arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="t", clock=clock,
        sleep=clock.sleep, stale_after=3,
    )  # fmt: skip
    return loop, arm, clock


def test_loop_faults_are_recorded_once_each_with_time_and_source() -> None:
    loop, arm, clock = _paced_loop()
    loop.submit(ArmCommand("enable"))
    for _ in range(5):
        loop.tick()
        clock.t += 0.001
    frozen = arm.read()  # the arm's time stops (enabled): stale after 3 ticks
    arm.read = lambda: frozen  # type: ignore[method-assign]
    for _ in range(5):
        snap = loop.tick()
        clock.t += 0.001
    assert [f.code for f in snap.faults] == ["stale_state"]
    stale = snap.faults[0]
    assert (stale.source, stale.t_s, stale.message) == ("loop", frozen.t_s, "arm time did not advance for 3 ticks")
    clock.t += 0.3
    loop.tick()  # a stall: a second, different loop fault beside the first
    clock.t += 0.3
    snap = loop.tick()  # and another: still one watchdog fault
    assert [f.code for f in snap.faults] == ["stale_state", "watchdog"]
    dog = snap.faults[1]
    assert (dog.source, dog.t_s) == ("loop", 0.0) and re.fullmatch(
        r"loop stalled: 30\d\.\d ms between ticks", dog.message
    )


def test_the_hold_step_keeps_the_refused_steps_values_and_says_why() -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    loop.submit(ArmCommand("enable"))
    good = loop.run_ticks(50)
    assert good is not None and good.step.notes == ()
    real_step = ctrl.step
    produced = []

    def nan_step(*args: object) -> object:
        step = real_step(*args)  # type: ignore[arg-type]
        produced.append(step)
        q = np.array(step.q_cmd_rad)
        q[0] = math.nan
        return dataclasses.replace(step, q_cmd_rad=q)

    ctrl.step = nan_step  # type: ignore[method-assign]
    snap = loop.tick()
    refused, s = produced[-1], snap.step
    assert s.notes == ("hold: controller output unusable",)
    np.testing.assert_array_equal(s.q_cmd_rad, snap.arm.q_rad)
    for name in ("setpoint_m", "anchor_m", "ee_position_m", "force_n", "force_detectable", "mode", "gains", "faults"):
        assert getattr(s, name) is getattr(refused, name), name
    assert [f.code for f in snap.faults] == ["guard_nonfinite"]


def test_a_bad_first_reading_holds_with_an_empty_step() -> None:
    """Before any good tick there is no step to copy: the hold step is zeros, not detectable, the
    controller's mode and gains, and the set-point is the home pose (ignored: the arm is stopped)."""
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    good = arm.read()
    q = np.array(good.q_rad)
    q[2] = math.inf
    arm.read = lambda: dataclasses.replace(good, q_rad=q)  # type: ignore[method-assign]
    snap = loop.tick()
    s = snap.step
    assert [f.code for f in snap.faults] == ["bad_state"] and snap.stopped
    assert s.notes == ("hold: controller output unusable",) and s.faults == ()
    for name in ("setpoint_m", "anchor_m", "ee_position_m", "force_n"):
        np.testing.assert_array_equal(getattr(s, name), np.zeros(3), err_msg=name)
    assert s.force_detectable is False and s.mode == ctrl.mode and s.gains == ctrl.gains
    np.testing.assert_array_equal(s.q_cmd_rad, workpartner_description().home_q_rad)


def test_a_bad_reading_after_good_ones_holds_the_last_command() -> None:
    """q reads NaN: the set-point sent is the last one commanded (the measured pose is unusable), not home."""
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    loop = ControlLoop(arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="t",
                       paced=False)  # fmt: skip
    loop.submit(ArmCommand("enable"))
    last = loop.run_ticks(20)
    assert last is not None
    good = arm.read()
    q = np.array(good.q_rad)
    q[0] = math.nan
    arm.read = lambda: dataclasses.replace(good, q_rad=q)  # type: ignore[method-assign]
    sent: list[np.ndarray] = []
    command = arm.command
    arm.command = lambda q_rad: (sent.append(np.array(q_rad)), command(q_rad))  # type: ignore[method-assign,func-returns-value]
    snap = loop.tick()
    assert [f.code for f in snap.faults] == ["bad_state"]
    np.testing.assert_array_equal(sent[-1], last.step.q_cmd_rad)
    np.testing.assert_array_equal(snap.step.q_cmd_rad, last.step.q_cmd_rad)


def test_the_loop_names_what_it_refuses() -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    loop = ControlLoop(arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="t",
                       paced=False)  # fmt: skip
    with pytest.raises(TypeError) as err:
        loop.submit("enable")  # type: ignore[arg-type]
    assert str(err.value) == "command must be a ControlRequest, ArmCommand or world value, got str"
    loop.run_ticks(2)
    arm.close()
    fut = loop.submit(ArmCommand("enable"))
    loop.tick()
    assert str(fut.exception(timeout=0)) == "enable refused by the arm: enable refused: the simulated arm is closed"


def test_reset_restarts_the_overrun_count() -> None:
    """After an overrun fault and a reset, it takes the full count of consecutive overruns to fault again."""
    loop, arm, clock = _paced_loop()
    loop.overrun_fault_after = 10
    command = arm.command

    def slow(q: np.ndarray) -> None:
        command(q)
        clock.t += 0.0015  # every tick overruns its 1 ms period

    arm.command = slow  # type: ignore[method-assign]
    for k in range(1, 11):
        snap = loop.tick()
        assert ("overrun" in [f.code for f in snap.faults]) == (k == 10), k
    loop.submit(ArmCommand("reset"))
    for k in range(1, 11):
        snap = loop.tick()
        assert ("overrun" in [f.code for f in snap.faults]) == (k == 10), k


def test_late_ticks_count_as_overruns_even_when_quick() -> None:
    """A tick started more than two periods after the previous one overran, however short its compute."""
    loop, _arm, clock = _paced_loop()
    loop.overrun_fault_after = 5
    loop.tick()
    for gap_s, overruns in ((0.0019, 0), (0.0021, 1)):
        clock.t += gap_s
        loop.tick()
        assert loop.stats.overruns == overruns, gap_s
    for _ in range(3):
        clock.t += 0.0025
        assert loop.tick().faults == ()
    clock.t += 0.0025
    snap = loop.tick()  # the fifth late tick in a row
    assert [f.code for f in snap.faults] == ["overrun"] and snap.stopped
    assert snap.faults[0].message == "5 consecutive ticks overran the period"
    assert (snap.faults[0].t_s, snap.faults[0].source) == (snap.t_s, "loop")


def test_the_snapshot_of_a_fault_tick_says_disabled_though_the_reading_was_enabled() -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    loop = ControlLoop(arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="t",
                       paced=False)  # fmt: skip
    loop.submit(ArmCommand("enable"))
    assert loop.tick().tick == 1
    for k in range(2, 5):
        state = arm.read()
        snap = loop.tick()
        assert snap.tick == k and snap.backend == "t" and snap.loop is loop._timing.stats
        assert snap.arm is state and snap.t_s == state.t_s  # this tick's reading (SimArm caches it)
    assert snap.enabled and snap.arm.enabled and not snap.stopped
    good = arm.read()
    q = np.array(good.q_rad)
    q[1] = math.nan
    arm.read = lambda: dataclasses.replace(good, q_rad=q)  # type: ignore[method-assign]
    snap = loop.tick()
    assert snap.arm.enabled and not snap.arm.stopped  # what the arm said before the loop stopped it
    assert not snap.enabled and snap.stopped and snap.tick == 5


@pytest.mark.parametrize(("side", "beyond_rad", "fault"), [("min", 0.0, False), ("min", -0.005, True),
                                                           ("max", 0.0, False), ("max", 0.005, True)])  # fmt: skip
def test_the_guard_allows_a_set_point_on_the_tolerance_and_refuses_one_past_it_on_both_sides(
    side: str, beyond_rad: float, fault: bool
) -> None:
    """The loop's bounds are the joint limits widened by LIMIT_TOL_RAD: on them is allowed, past them not."""
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    bound = loop.guard.q_min_rad[2] if side == "min" else loop.guard.q_max_rad[2]
    real_step = ctrl.step

    def at_bound(*args: object) -> object:
        step = real_step(*args)  # type: ignore[arg-type]
        q = np.array(step.q_cmd_rad)
        q[2] = bound + beyond_rad
        return dataclasses.replace(step, q_cmd_rad=q)

    ctrl.step = at_bound  # type: ignore[method-assign]
    snap = loop.tick()  # disabled: no speed check, only the limits
    assert ("guard_joint_limit" in [f.code for f in snap.faults]) == fault, snap.faults


@pytest.mark.parametrize("side", ["min", "max"])
def test_the_guard_names_the_joint_past_its_bound_not_one_on_it(side: str) -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    bounds = loop.guard.q_min_rad if side == "min" else loop.guard.q_max_rad
    past = -0.005 if side == "min" else 0.005
    real_step = ctrl.step

    def corrupt(*args: object) -> object:
        step = real_step(*args)  # type: ignore[arg-type]
        q = np.array(step.q_cmd_rad)
        q[1], q[2] = bounds[1], bounds[2] + past  # shoulder_pitch on its bound, the elbow past its own
        return dataclasses.replace(step, q_cmd_rad=q)

    ctrl.step = corrupt  # type: ignore[method-assign]
    snap = loop.tick()
    f = next(f for f in snap.faults if f.code == "guard_joint_limit")
    assert f.message == f"set-point of elbow outside its limits: {bounds[2] + past:.4f} rad"
    assert (f.t_s, f.source) == (snap.t_s, "loop")


@pytest.mark.parametrize(("factor", "enabled", "fault"), [(0.9, True, False), (1.1, True, True), (20.0, False, False)])
def test_the_speed_guard_names_the_joint_over_its_own_limit_and_only_while_enabled(
    factor: float, enabled: bool, fault: bool
) -> None:
    """shoulder_pitch (the slowest joint) 10 % over its guard limit is named, though faster joints have higher
    limits; 10 % under passes; a disabled arm ignores set-points, so their speed is not checked."""
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    if enabled:
        loop.submit(ArmCommand("enable"))
    loop.run_ticks(20)
    step_rad = factor * loop.guard.dq_max_rad_s[1] * loop.period_s
    real_step = ctrl.step

    produced = []

    def jump(*args: object) -> object:
        step = real_step(*args)  # type: ignore[arg-type]
        q = np.array(step.q_cmd_rad)
        q[1] += step_rad
        produced.append(dataclasses.replace(step, q_cmd_rad=q))
        return produced[-1]

    ctrl.step = jump  # type: ignore[method-assign]
    snap = loop.tick()
    codes = [f.code for f in snap.faults]
    assert ("guard_speed" in codes) == fault, snap.faults
    if fault:
        f = snap.faults[codes.index("guard_speed")]
        assert re.fullmatch(r"set-point of shoulder_pitch moves at [\d.]+ rad/s", f.message), f.message
        assert (f.t_s, f.source) == (snap.t_s, "loop")
        assert snap.step.setpoint_m is produced[-1].setpoint_m  # the hold step keeps the refused step's values
        assert snap.step.notes == ("hold: controller output unusable",)


def test_a_non_finite_time_and_a_refusing_controller_fault_with_their_reasons() -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl = Controller(ArmModel.from_description(arm.description))
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="t", paced=False)
    loop.run_ticks(3)
    good = arm.read()
    arm.read = lambda: dataclasses.replace(good, t_s=math.nan)  # type: ignore[method-assign]
    snap = loop.tick()
    f = snap.faults[0]
    assert (f.code, f.message, f.t_s, f.source) == ("bad_state", "arm reported non-finite t_s", 0.0, "loop")

    arm2 = SimArm(workpartner_description(), control_period_s=0.001)
    ctrl2 = Controller(ArmModel.from_description(arm2.description))
    loop2 = ControlLoop(arm2, ctrl2, rate_hz=1000.0, backend="t", paced=False)

    def refuse(*args: object) -> object:
        raise ValueError("dt_s out of range")

    ctrl2.step = refuse  # type: ignore[method-assign]
    snap = loop2.tick()
    f = snap.faults[0]
    assert (f.code, f.message, f.source) == (
        "controller_error",
        "controller refused the state: dt_s out of range",
        "loop",
    )
    assert f.t_s == snap.t_s == 0.0
    assert snap.stopped and snap.step.notes == ("hold: controller output unusable",)


def test_a_cancelled_command_does_not_hold_up_the_ones_behind_it() -> None:
    arm = SimArm(workpartner_description(), control_period_s=0.001)
    loop = ControlLoop(arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="t",
                       paced=False)  # fmt: skip
    loop.submit(ArmCommand("enable"))
    loop.tick()
    assert loop.submit(ArmCommand("disable")).cancel()
    stop = loop.submit(ArmCommand("stop"))
    snap = loop.tick()
    assert stop.done() and stop.exception(timeout=0) is None and snap.stopped


# --- the loop's set-point guard, called directly (its arithmetic on plain floats) ----------------------------


def _guard_and_state(enabled: bool = True) -> tuple[SetpointGuard, ArmState, np.ndarray]:
    desc = workpartner_description()
    q = np.array(desc.home_q_rad)
    zeros = frozen_array(np.zeros(desc.nq))
    state = ArmState(t_s=1.0, q_rad=frozen_array(q), dq_rad_s=zeros, current_a=zeros, wrench=None,
                     enabled=enabled, stopped=False, faults=())  # fmt: skip
    return SetpointGuard(desc, 0.001), state, q


def test_the_speed_guard_allows_exactly_its_limit() -> None:
    guard, state, q = _guard_and_state()
    target = q.copy()
    target[1] += guard.dq_max_rad_s[1] * guard.period_s  # shoulder_pitch at its guard limit, to the last bit
    assert guard.check(state, target, None) is None
    target[1] += 1e-6 * guard.period_s  # 1e-6 rad/s past it: refused
    assert guard.check(state, target, None) == ("guard_speed", "set-point of shoulder_pitch moves at 0.553 rad/s")


def test_the_speed_guard_names_the_joint_over_its_limit_the_most_and_its_own_speed() -> None:
    guard, state, q = _guard_and_state()
    target, period, limit = q.copy(), guard.period_s, guard.dq_max_rad_s
    target[1] += (limit[1] + 0.5) * period  # slow joint, 0.5 rad/s over its limit
    target[3] -= (limit[3] + 0.3) * period  # faster joint, faster in rad/s but only 0.3 over its own limit
    code, message = guard.check(state, target, None)  # type: ignore[misc]
    speed = abs(target[1] - q[1]) / period
    assert (code, message) == ("guard_speed", f"set-point of shoulder_pitch moves at {speed:.3f} rad/s")
    last = q.copy()
    last[3] += 0.5 * limit[3] * period  # measured from the last command: now the wrist is ~0.96 over, ahead
    assert guard.check(state, target, last)[1].startswith("set-point of wrist_pitch moves at")  # type: ignore[index]


def test_the_speed_guard_names_the_first_of_two_joints_equally_over() -> None:
    guard, state, q = _guard_and_state()
    last, target = q.copy(), q.copy()
    last[3] = last[4] = 0.0  # wrist_pitch and wrist_roll share a speed limit: the same excess, to the bit
    target[3] = target[4] = (guard.dq_max_rad_s[3] + 0.25) * guard.period_s
    assert guard.dq_max_rad_s[3] == guard.dq_max_rad_s[4]
    assert guard.check(state, target, last)[1].startswith("set-point of wrist_pitch ")  # type: ignore[index]
    assert guard.check(dataclasses.replace(state, enabled=False), target, last) is None  # disabled: not checked
