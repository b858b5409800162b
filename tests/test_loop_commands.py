"""Commands into the loop as values: partial gains merged at the tick, world values applied by the loop."""

from __future__ import annotations

import pytest
from loop_support import ideal_loop

from controller import Controller
from controller.commands import ArmCommand, CommandRefused
from controller.kinematics import ArmModel
from controller.modes import PRESETS
from controller.types import ControlRequest, Gains, GainsChange, ModeCommand
from hardware.description import simpartner_description
from hardware.sim import SimArm
from hardware.world import Payload, Wall
from server.control.loop import ControlLoop

K = (1234.0, 1234.0, 1234.0)
D = (55.0, 66.0, 77.0)


def test_two_partial_gains_edits_in_one_tick_both_take_effect() -> None:
    """Two clients each change one gain before the loop ticks: neither edit is lost (merged in the loop,
    not onto a stale snapshot on the HTTP thread)."""
    loop, ctrl = ideal_loop("simpartner")
    loop.submit(ControlRequest(mode=ModeCommand("follow")))
    loop.run_ticks(2)
    before = ctrl.gains
    f1 = loop.submit(ControlRequest(gains_change=GainsChange(stiffness_n_per_m=K)))
    f2 = loop.submit(ControlRequest(gains_change=GainsChange(damping_ns_per_m=D)))
    snap = loop.run_ticks(1)
    assert f1.result(timeout=0) is None and f2.result(timeout=0) is None
    assert snap is not None and snap.step.gains == Gains(before.mass_kg, D, K)
    # A later mode change in the same tick loads the preset and drops the earlier partial edit.
    loop.submit(ControlRequest(gains_change=GainsChange(mass_kg=(9.0, 9.0, 9.0))))
    loop.submit(ControlRequest(mode=ModeCommand("hold")))
    loop.submit(ControlRequest(gains_change=GainsChange(stiffness_n_per_m=K)))
    snap = loop.run_ticks(1)
    assert snap is not None and snap.step.gains == PRESETS["hold"].with_changes(stiffness_n_per_m=K)


def test_partial_gains_are_validated_and_merge_in_order() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        GainsChange(mass_kg=(0.0, 1.0, 1.0))  # below 0.1 kg
    with pytest.raises(ValueError, match="stiffness_n_per_m"):
        GainsChange(stiffness_n_per_m=(float("nan"), 1.0, 1.0))
    a = ControlRequest(gains_change=GainsChange(stiffness_n_per_m=K))
    b = ControlRequest(gains_change=GainsChange(stiffness_n_per_m=(1.0, 2.0, 3.0), damping_ns_per_m=D))
    assert a.merged(b).gains_change == GainsChange(stiffness_n_per_m=(1.0, 2.0, 3.0), damping_ns_per_m=D)
    full = ControlRequest(gains=PRESETS["follow"])
    assert full.merged(a) == ControlRequest(gains=PRESETS["follow"].with_changes(stiffness_n_per_m=K))
    with pytest.raises(ValueError, match="action"):
        ArmCommand("dance")  # type: ignore[arg-type]


def test_world_values_are_applied_by_the_loop_at_its_tick() -> None:
    arm = SimArm(simpartner_description(), control_period_s=0.002)
    loop = ControlLoop(
        arm,
        Controller(ArmModel.from_description(arm.description)),
        rate_hz=500.0,
        backend="sim",
        paced=False,
        world=arm,
    )
    assert loop.simulated and loop.force_limit_n == 150.0
    fut = loop.submit(Payload(1.5))
    wall = Wall(enabled=True, point_m=(0.7, 0.0, 0.0))
    fut_wall = loop.submit(wall)
    assert arm.world.payload == Payload() and not fut.done()  # not before the tick
    loop.run_ticks(1)
    assert fut.result(timeout=0) is None and fut_wall.result(timeout=0) is None
    assert arm.world.payload == Payload(1.5) and arm.world.wall == wall
    arm.close()


def test_world_values_are_refused_with_a_reason_without_a_simulated_world() -> None:
    loop, _ = ideal_loop("simpartner")
    assert not loop.simulated
    fut = loop.submit(Payload(1.0))
    loop.run_ticks(1)
    exc = fut.exception(timeout=0)
    assert isinstance(exc, CommandRefused) and exc.args[0] == "no simulated world on the 'ideal' backend"
