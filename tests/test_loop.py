"""The control loop: deterministic ticks on a fake clock, overruns, NaN, faults, stop latch, inbox."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.commands import ArmCommand, CommandRefused
from controller.types import ControlRequest, Gains, ModeCommand, Step
from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription, simpartner_description
from server.control.loop import ControlLoop

PRESET = Gains(mass_kg=(5.0,) * 3, damping_ns_per_m=(100.0,) * 3, stiffness_n_per_m=(0.0,) * 3)


class FakeClock:
    """A clock the test advances; ``sleep`` advances it too."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


class FakeArm:
    """An in-process arm: joints reach the set-point each command (when enabled), honours the latch."""

    def __init__(self, desc: ArmDescription, clock: FakeClock | None = None, compute_s: float = 0.0) -> None:
        self._desc = desc
        self.q = np.array(desc.home_q_rad, dtype=float)
        self.t_s = 0.0
        self.enabled = False
        self.stopped = False
        self.nan_next = False
        self.clock = clock
        self.compute_s = compute_s  # fake-clock time one command() takes
        self.commands: list[np.ndarray] = []
        self.stop_calls = 0
        self.faults: tuple[Fault, ...] = ()

    @property
    def description(self) -> ArmDescription:
        return self._desc

    def read(self) -> ArmState:
        q = self.q.copy()
        if self.nan_next:
            q[0] = math.nan
        n = len(q)
        return ArmState(
            t_s=self.t_s,
            q_rad=frozen_array(q),
            dq_rad_s=frozen_array(np.zeros(n)),
            current_a=frozen_array(np.zeros(n)),
            wrench=None,
            enabled=self.enabled,
            stopped=self.stopped,
            faults=self.faults,
        )

    def command(self, q_rad: np.ndarray) -> None:
        self.commands.append(np.array(q_rad))
        if self.enabled and not self.stopped:
            self.q = np.array(q_rad, dtype=float)
        self.t_s += 0.001
        if self.clock is not None:
            self.clock.t += self.compute_s

    def enable(self) -> None:
        if self.stopped or self.faults:
            raise ArmError("stopped or faulted")
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False

    def stop(self) -> None:
        self.stop_calls += 1
        self.stopped = True
        self.enabled = False

    def reset(self) -> None:
        self.stopped = False
        self.faults = ()

    def close(self) -> None:
        self.enabled = False


class FakeController:
    """Moves joint 0 by ``dq_step`` per step while enabled; tracks the measured pose otherwise."""

    def __init__(self, dq_step: float = 0.0005) -> None:
        self.dq_step = dq_step
        self._mode = ModeCommand("follow")
        self._gains = PRESET
        self.requests: list[ControlRequest] = []
        self.resets = 0
        self.fault: Fault | None = None

    @property
    def mode(self) -> ModeCommand:
        return self._mode

    @property
    def gains(self) -> Gains:
        return self._gains

    @property
    def force_limit_n(self) -> float:
        return 150.0

    def reset(self) -> None:
        self.resets += 1
        self.fault = None

    def set_payload(self, mass_kg: float) -> None:
        self.payload_kg = mass_kg

    def rebias(self, reanchor: bool = True) -> None:
        self.rebiased = reanchor

    def payload_problem(self) -> str | None:
        return None

    def step(self, state: ArmState, request: ControlRequest | None, dt_s: float) -> Step:
        if request is not None:
            self.requests.append(request)
            if request.mode is not None:
                self._mode = request.mode
            if request.gains is not None:
                self._gains = request.gains
        q = np.array(state.q_rad)
        if state.enabled and not state.stopped:
            q[0] += self.dq_step
        z = frozen_array(np.zeros(3))
        faults = (self.fault,) if self.fault else ()
        return Step(frozen_array(q), z, z, z, z, True, self._mode, self._gains, faults)


def make_loop(compute_s: float = 0.0, **kw: object) -> tuple[ControlLoop, FakeArm, FakeController, FakeClock]:
    clock = FakeClock()
    arm = FakeArm(simpartner_description(), clock, compute_s)
    ctrl = FakeController()
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="fake", clock=clock, sleep=clock.sleep, **kw)  # type: ignore[arg-type]
    return loop, arm, ctrl, clock


def advance(loop: ControlLoop, clock: FakeClock, n: int) -> None:
    for _ in range(n):
        loop.tick()
        clock.t += loop.period_s - (clock.t - loop._last_start)  # type: ignore[operator]


def test_fake_clock_drives_ticks_deterministically() -> None:
    loop, arm, _, clock = make_loop(compute_s=0.0002)
    assert loop.latest() is None
    fut = loop.submit(ArmCommand("enable"))
    advance(loop, clock, 10)
    assert fut.result(timeout=0) is None
    snap = loop.latest()
    assert snap is not None and snap.tick == 10 and snap.enabled
    # 10 ticks enabled, 0.5 mrad each
    assert arm.q[0] == pytest.approx(simpartner_description().home_q_rad[0] + 10 * 0.0005)
    stats = loop.stats
    assert stats.period_mean_ms == pytest.approx(1.0)
    assert stats.achieved_rate_hz == pytest.approx(1000.0)
    assert stats.tick_p99_ms == pytest.approx(0.2)
    assert stats.overruns == 0 and stats.ticks == 10
    # the same sequence gives the same result
    loop2, arm2, _, clock2 = make_loop(compute_s=0.0002)
    loop2.submit(ArmCommand("enable"))
    advance(loop2, clock2, 10)
    assert np.array_equal(arm.q, arm2.q)


def test_slow_tick_is_counted_as_overrun_and_sustained_overruns_fault() -> None:
    loop, arm, _, clock = make_loop(compute_s=0.0002, overrun_fault_after=5)
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 3)
    arm.compute_s = 0.0015  # one slow tick: 1.5 ms > 1 ms period
    loop.tick()
    arm.compute_s = 0.0002
    clock.t = loop._last_start + 0.002  # type: ignore[operator]  # the next deadline, as the paced thread does
    advance(loop, clock, 3)
    assert loop.stats.overruns == 1
    assert not loop.latest().faults  # type: ignore[union-attr]
    arm.compute_s = 0.002
    for _ in range(5):
        loop.tick()
    snap = loop.latest()
    assert snap is not None
    assert [f.code for f in snap.faults] == ["overrun"]
    assert snap.stopped and not snap.enabled and arm.stopped


def test_nan_from_the_arm_faults_instead_of_propagating() -> None:
    loop, arm, _, clock = make_loop()
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 5)
    q_before = arm.q.copy()
    arm.nan_next = True
    snap = loop.tick()
    assert [f.code for f in snap.faults] == ["bad_state"]
    assert "q_rad" in snap.faults[0].message
    assert arm.stopped and not snap.enabled
    assert np.all(np.isfinite(arm.commands[-1]))  # never a NaN to the drives
    assert np.all(np.isfinite(snap.step.q_cmd_rad))
    np.testing.assert_array_equal(arm.q, q_before)  # held
    arm.nan_next = False
    advance(loop, clock, 5)
    assert loop.latest().faults  # type: ignore[union-attr]  # latched until reset


def test_fault_stops_and_only_reset_clears_reset_never_enables() -> None:
    loop, arm, ctrl, clock = make_loop()
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 3)
    ctrl.fault = Fault("force_limit", "estimated force 180 N over 150 N", 0.003, "controller")
    advance(loop, clock, 1)
    snap = loop.latest()
    assert snap is not None and [f.code for f in snap.faults] == ["force_limit"]
    assert arm.stopped and arm.stop_calls == 1
    fut = loop.submit(ArmCommand("enable"))
    advance(loop, clock, 1)
    with pytest.raises(CommandRefused, match="stopped"):
        fut.result(timeout=0)
    q_held = arm.q.copy()
    advance(loop, clock, 100)
    np.testing.assert_array_equal(arm.q, q_held)  # stop never re-enables by itself
    assert not loop.latest().enabled  # type: ignore[union-attr]
    loop.submit(ArmCommand("reset"))
    advance(loop, clock, 2)
    snap = loop.latest()
    assert snap is not None and not snap.faults and not snap.stopped
    assert not snap.enabled and ctrl.resets == 1  # reset never enables
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 2)
    assert loop.latest().enabled  # type: ignore[union-attr]


def test_stop_latches_and_enable_is_refused_until_reset() -> None:
    loop, arm, _, clock = make_loop()
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 2)
    loop.submit(ArmCommand("stop"))
    advance(loop, clock, 1)
    assert loop.latest().stopped and arm.stopped  # type: ignore[union-attr]
    f = loop.submit(ArmCommand("enable"))
    advance(loop, clock, 1)
    assert isinstance(f.exception(timeout=0), CommandRefused)
    advance(loop, clock, 50)
    assert loop.latest().stopped and not arm.enabled  # type: ignore[union-attr]


def test_requests_merge_in_order_and_reach_the_controller_once_per_tick() -> None:
    loop, _, ctrl, clock = make_loop()
    stiff = PRESET.with_changes(stiffness_n_per_m=(5000.0, 5000.0, 5000.0))
    f1 = loop.submit(ControlRequest(mode=ModeCommand("hold")))
    f2 = loop.submit(ControlRequest(gains=stiff))
    assert not f1.done()
    advance(loop, clock, 1)
    assert f1.done() and f2.done()
    assert ctrl.requests == [ControlRequest(mode=ModeCommand("hold"), gains=stiff)]
    # a later mode change drops earlier gains (the mode loads its preset)
    loop.submit(ControlRequest(gains=stiff))
    loop.submit(ControlRequest(mode=ModeCommand("push", "z", 10.0)))
    advance(loop, clock, 1)
    assert ctrl.requests[-1] == ControlRequest(mode=ModeCommand("push", "z", 10.0))
    assert loop.latest().step.mode == ModeCommand("push", "z", 10.0)  # type: ignore[union-attr]
    with pytest.raises(TypeError):
        loop.submit("enable")  # type: ignore[arg-type]


def test_guard_faults_on_too_fast_a_set_point() -> None:
    loop, arm, ctrl, clock = make_loop()
    loop.submit(ArmCommand("enable"))
    advance(loop, clock, 2)
    ctrl.dq_step = 0.1  # 100 rad/s
    q = arm.q.copy()
    advance(loop, clock, 1)
    snap = loop.latest()
    assert snap is not None and [f.code for f in snap.faults] == ["guard_speed"]
    assert "shoulder" in snap.faults[0].message or "rad/s" in snap.faults[0].message
    np.testing.assert_array_equal(arm.q, q)


def test_watchdog_faults_on_a_stalled_loop() -> None:
    loop, _, _, clock = make_loop()
    advance(loop, clock, 2)
    clock.t += 0.3
    snap = loop.tick()
    assert [f.code for f in snap.faults] == ["watchdog"]


def test_subscriber_gets_every_tick_and_a_full_queue_counts_drops() -> None:
    loop, _, _, clock = make_loop()
    sub = loop.subscribe(maxlen=50)
    advance(loop, clock, 30)
    got = sub.drain()
    assert [s.tick for s in got] == list(range(1, 31))
    advance(loop, clock, 80)
    assert len(sub.drain()) == 50 and sub.drops == 30
    loop.unsubscribe(sub)
    advance(loop, clock, 5)
    assert len(sub) == 0
    one = loop.subscribe(maxlen=1)  # the smallest queue holds one snapshot; none is refused
    advance(loop, clock, 3)
    assert [s.tick for s in one.drain()] == [116] and one.drops == 2
    with pytest.raises(ValueError, match=r"^maxlen must be >= 1, got 0$"):
        loop.subscribe(maxlen=0)


def test_thread_runs_paced_and_stops() -> None:
    arm = FakeArm(simpartner_description())
    loop = ControlLoop(arm, FakeController(), rate_hz=500.0, backend="fake")
    loop.start()
    try:
        snap = loop.wait_tick(100, timeout_s=5.0)
        assert snap is not None and snap.tick > 100
        fut = loop.submit(ArmCommand("enable"))
        assert fut.result(timeout=2.0) is None
        n0 = loop.latest().tick  # type: ignore[union-attr]
        assert loop.wait_tick(n0 + 500, timeout_s=10.0).tick > n0 + 500  # type: ignore[union-attr]
        # The loop's own period record, not a wall-clock window: a stall of this loaded VM moves a few
        # periods, not the median.
        periods = loop._timing.periods[: min(loop._timing.n_periods, 2000)]
        assert 1.8e-3 < float(np.median(periods)) < 2.2e-3, np.median(periods)
    finally:
        loop.stop()
    assert not loop.running
    fut = loop.submit(ArmCommand("disable"))
    loop.stop()  # a stopped loop refuses what is still queued
    assert isinstance(fut.exception(timeout=0), CommandRefused)


def test_real_controller_on_the_sim_force_limit_holds_until_reset() -> None:
    from controller import Controller
    from controller.kinematics import ArmModel
    from hardware.sim import SimArm
    from hardware.world import ExternalForce

    arm = SimArm(simpartner_description(), control_period_s=0.001)
    loop = ControlLoop(
        arm, Controller(ArmModel.from_description(arm.description)), rate_hz=1000.0, backend="sim", paced=False
    )
    loop.submit(ArmCommand("enable"))
    loop.submit(ControlRequest(mode=ModeCommand("follow")))
    snap = loop.run_ticks(200)
    assert snap is not None and snap.enabled and not snap.faults
    arm.set_world(ExternalForce((200.0, 0.0, 0.0), start_s=snap.t_s))  # over the 150 N limit
    snap = loop.run_ticks(100)
    assert snap is not None and "force_limit" in [f.code for f in snap.faults]
    assert snap.stopped and not snap.enabled
    arm.set_world(ExternalForce((0.0, 0.0, 0.0)))
    held = loop.run_ticks(300)
    assert held is not None
    q_held = np.array(held.arm.q_rad)
    snap = loop.run_ticks(300)
    assert snap is not None and snap.stopped
    np.testing.assert_allclose(snap.arm.q_rad, q_held, atol=1e-6)  # the stopped arm holds, never re-enables
    fut = loop.submit(ArmCommand("enable"))
    loop.run_ticks(1)
    assert isinstance(fut.exception(timeout=0), CommandRefused)
    loop.submit(ArmCommand("reset"))
    snap = loop.run_ticks(5)
    assert snap is not None and not snap.faults and not snap.stopped and not snap.enabled


def test_replay_fixtures_stability_and_world_commands_are_applied_or_refused_with_their_reason() -> None:
    """The inbox's other commands, each through the real controller: a refusal comes back on the command's
    future with the controller's own reason, and an accepted one shows in the next snapshot."""
    from loop_support import ideal_loop

    from controller.commands import FixturePlane, FixturesConfig, ReplayStart, StabilitySetting
    from hardware.world import ExternalForce

    loop, _ = ideal_loop()
    snap = loop.run_ticks(5)
    assert snap is not None
    x, dx = np.array(snap.step.setpoint_m), np.array([0.01, 0.0, 0.0])

    def refusal(command: object) -> str:
        fut = loop.submit(command)  # type: ignore[arg-type]
        loop.run_ticks(1)
        exc = fut.exception(timeout=0)
        assert isinstance(exc, CommandRefused), exc
        return str(exc.args[0])

    assert refusal(ReplayStart(key=1, points=10)) == "replay refused: the arm is not enabled (or faulted, or stopped)"
    # A keep-out plane 10 mm beyond the set-point along +x (allowed side -x): the set-point lies inside it.
    behind = FixturesConfig(planes=(FixturePlane(tuple(x - dx), (-1.0, 0.0, 0.0)),))
    assert refusal(behind) == "fixtures refused: the present set-point would lie 10.0 mm inside a forbidden region"
    assert refusal(ExternalForce((5.0, 0.0, 0.0))) == "no simulated world on the 'ideal' backend"
    ahead = FixturesConfig(planes=(FixturePlane(tuple(x + dx), (-1.0, 0.0, 0.0)),))
    fut = loop.submit(ahead)
    snap = loop.run_ticks(1)
    assert fut.result(timeout=0) is None and snap is not None
    assert snap.step.fixture_distance_m == pytest.approx(0.01, abs=1e-6)  # the plane is taken
    assert snap.step.stability.enabled
    for enabled in (False, True):
        fut = loop.submit(StabilitySetting(enabled=enabled))
        snap = loop.run_ticks(1)
        assert fut.result(timeout=0) is None and snap is not None and snap.step.stability.enabled is enabled
