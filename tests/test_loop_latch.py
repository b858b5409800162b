"""The loop's own stop latch, over an arm that latches nothing: its ``stop()`` only disables and its
``enable()`` never refuses. Whatever holds the arm after a stop or a fault here is the loop alone."""

from __future__ import annotations

import numpy as np
import pytest

from controller.commands import ArmCommand
from controller.commands import CommandRefused as Refused
from controller.types import Gains, ModeCommand, Step
from hardware.base import ArmState, Fault, frozen_array
from hardware.description import ArmDescription, simpartner_description
from server.control.loop import ControlLoop

STOPPED = "enable refused: the arm is stopped; reset first"
FAULTED = "enable refused: faults are active; reset first"
GAINS = Gains(mass_kg=(5.0,) * 3, damping_ns_per_m=(100.0,) * 3, stiffness_n_per_m=(0.0,) * 3)


class Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


class ForgetfulArm:
    """Follows set-points while enabled; ``stop()`` disables without latching; ``enable()`` always works."""

    def __init__(self, desc: ArmDescription) -> None:
        self._desc = desc
        self.q = np.array(desc.home_q_rad, dtype=float)
        self.t_s = 0.0
        self.enabled = False
        self.enable_calls = 0
        self.stop_calls = 0

    @property
    def description(self) -> ArmDescription:
        return self._desc

    def read(self) -> ArmState:
        n = len(self.q)
        z = frozen_array(np.zeros(n))
        return ArmState(self.t_s, frozen_array(self.q), z, z, None, self.enabled, False)

    def command(self, q_rad: np.ndarray) -> None:
        if self.enabled:
            self.q = np.array(q_rad, dtype=float)
        self.t_s += 0.001

    def enable(self) -> None:
        self.enable_calls += 1
        self.enabled = True

    def disable(self) -> None:
        self.enabled = False

    def stop(self) -> None:
        self.stop_calls += 1
        self.enabled = False

    def reset(self) -> None:
        pass

    def close(self) -> None:
        self.enabled = False


class Creeper:
    """Moves joint 0 by 0.5 mrad per step while the arm is enabled; may report a latched fault."""

    def __init__(self) -> None:
        self.fault: Fault | None = None

    mode = ModeCommand("follow")
    gains = GAINS
    force_limit_n = 150.0

    def reset(self) -> None:
        self.fault = None

    def payload_problem(self) -> str | None:
        return None

    def step(self, state: ArmState, request: object, dt_s: float) -> Step:
        q = np.array(state.q_rad)
        if state.enabled:
            q[0] += 0.0005
        z = frozen_array(np.zeros(3))
        return Step(frozen_array(q), z, z, z, z, True, self.mode, self.gains, (self.fault,) if self.fault else ())


def make() -> tuple[ControlLoop, ForgetfulArm, Creeper, Clock]:
    clock = Clock()
    arm = ForgetfulArm(simpartner_description())
    ctrl = Creeper()
    loop = ControlLoop(arm, ctrl, rate_hz=1000.0, backend="fake", clock=clock, sleep=clock.sleep)  # type: ignore[arg-type]
    return loop, arm, ctrl, clock


def tick(loop: ControlLoop, clock: Clock, n: int = 1) -> None:
    for _ in range(n):
        loop.tick()
        clock.t = loop._last_start + loop.period_s  # type: ignore[operator]


def act(loop: ControlLoop, clock: Clock, name: str) -> BaseException | None:
    fut = loop.submit(ArmCommand(name))  # type: ignore[arg-type]
    tick(loop, clock)
    return fut.exception(timeout=0)


def assert_held_by_the_loop(loop: ControlLoop, arm: ForgetfulArm, clock: Clock, refusal: str) -> None:
    """Enable is refused with ``refusal`` (the arm is never asked), for 100 ticks nothing moves and the
    snapshot says stopped, and the arm was stopped exactly once."""
    q = arm.q.copy()
    calls = arm.enable_calls
    for _ in range(3):
        err = act(loop, clock, "enable")
        assert isinstance(err, Refused) and str(err) == refusal, err
        tick(loop, clock, 30)
    assert arm.enable_calls == calls and not arm.enabled
    for _ in range(100):
        tick(loop, clock)
        snap = loop.latest()
        assert snap is not None and snap.stopped and not snap.enabled
    np.testing.assert_array_equal(arm.q, q)
    assert arm.stop_calls == 1


def test_stop_is_latched_by_the_loop_until_reset() -> None:
    loop, arm, _, clock = make()
    assert act(loop, clock, "enable") is None
    tick(loop, clock, 10)
    assert arm.q[0] == pytest.approx(
        simpartner_description().home_q_rad[0] + 11 * 0.0005
    )  # the enable tick and 10 more
    assert act(loop, clock, "stop") is None
    assert_held_by_the_loop(loop, arm, clock, STOPPED)
    assert act(loop, clock, "reset") is None
    tick(loop, clock, 50)
    snap = loop.latest()
    assert snap is not None and not snap.stopped and not snap.enabled and not arm.enabled  # reset never enables
    assert act(loop, clock, "enable") is None
    tick(loop, clock, 2)
    assert loop.latest().enabled and arm.enable_calls == 2  # type: ignore[union-attr]


def test_a_controller_fault_is_latched_by_the_loop() -> None:
    loop, arm, ctrl, clock = make()
    assert act(loop, clock, "enable") is None
    tick(loop, clock, 5)
    ctrl.fault = Fault("force_limit", "force 180.0 N over the limit 150 N", 0.005, "controller")
    tick(loop, clock)
    assert [f.code for f in loop.latest().faults] == ["force_limit"]  # type: ignore[union-attr]
    assert_held_by_the_loop(loop, arm, clock, STOPPED)
    assert act(loop, clock, "reset") is None
    tick(loop, clock, 50)
    snap = loop.latest()
    assert snap is not None and snap.faults == () and not snap.stopped and not snap.enabled


def test_a_loop_fault_is_latched_and_enable_in_its_tick_is_refused() -> None:
    """The watchdog fires at the start of a tick, before the inbox is read: an enable in that very tick is
    refused for the fault (the stop comes later in the same tick), and from then on for the stop."""
    loop, arm, _, clock = make()
    assert act(loop, clock, "enable") is None
    tick(loop, clock, 5)
    clock.t += 0.3  # a 300 ms gap between two ticks
    err = act(loop, clock, "enable")
    assert isinstance(err, Refused) and str(err) == FAULTED, err
    snap = loop.latest()
    assert snap is not None and [f.code for f in snap.faults] == ["watchdog"] and snap.stopped
    assert arm.stop_calls == 1 and not arm.enabled
    assert_held_by_the_loop(loop, arm, clock, STOPPED)
    assert act(loop, clock, "reset") is None
    tick(loop, clock, 20)
    snap = loop.latest()
    assert snap is not None and snap.faults == () and not snap.stopped and not arm.enabled


def test_enable_after_reset_in_the_same_tick_is_still_refused() -> None:
    """Reset and enable queued together: the enable sees the stopped snapshot of the tick before."""
    loop, arm, _, clock = make()
    assert act(loop, clock, "enable") is None
    assert act(loop, clock, "stop") is None
    reset = loop.submit(ArmCommand("reset"))
    enable = loop.submit(ArmCommand("enable"))
    tick(loop, clock)
    assert reset.exception(timeout=0) is None
    err = enable.exception(timeout=0)
    assert isinstance(err, Refused) and str(err) == STOPPED
    assert not arm.enabled and arm.enable_calls == 1


def test_enable_is_refused_with_the_controllers_payload_problem() -> None:
    """A payload the wrist sensor contradicts: the loop refuses enable with the controller's own words, the arm
    is never enabled, and the refusal goes when the problem does."""
    loop, arm, ctrl, clock = make()
    problem = "enable refused: payload configured 3.0 kg but the wrist sensor measures 1.5 kg"
    ctrl.payload_problem = lambda: problem  # type: ignore[method-assign]
    err = act(loop, clock, "enable")
    assert isinstance(err, Refused) and str(err) == problem, err
    tick(loop, clock, 5)
    assert not arm.enabled and arm.enable_calls == 0 and not loop.latest().enabled  # type: ignore[union-attr]
    ctrl.payload_problem = lambda: None  # type: ignore[method-assign]
    assert act(loop, clock, "enable") is None
    tick(loop, clock, 2)
    assert arm.enabled and arm.enable_calls == 1
