"""Both force estimates side by side: the current-based one computed alongside the sensor, their difference
in the Step, and the drift alarm when they disagree for a set time (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from controller import Controller, ControllerConfig
from controller.commands import ArmCommand
from controller.kinematics import workpartner_arm
from controller.types import ControlRequest, ModeCommand, Snapshot
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce
from server.control.loop import ControlLoop


def _loop(config: ControllerConfig) -> tuple[SimArm, ControlLoop]:
    arm = SimArm(workpartner_description(), seed=2)
    loop = ControlLoop(arm, Controller(workpartner_arm(), config), rate_hz=1000.0, backend="sim", paced=False)
    for cmd in (ArmCommand("enable"), ControlRequest(mode=ModeCommand("hold"))):
        loop.submit(cmd)
        loop.tick()
    return arm, loop


def _run(loop: ControlLoop, ticks: int) -> list[Snapshot]:
    return [loop.tick() for _ in range(ticks)]


def test_the_estimates_agree_on_a_push_and_the_drift_alarm_rings_on_a_drifting_sensor() -> None:
    """The alarm alone: whole-arm contact detection off (on, a sudden drift stops the arm: the next test)."""
    cfg = ControllerConfig(cross_check=True, cross_check_n=8.0, cross_check_s=0.2, collision=False)
    arm, loop = _loop(cfg)
    _run(loop, 500)
    arm.set_world(ExternalForce((0.0, 0.0, -30.0), start_s=arm.t_s))  # 30 N down on the hand
    snaps = _run(loop, 1000)
    assert abs(float(snaps[-1].step.force_n[2]) + 30.0) < 2.0
    # at rest the currents are biased by up to their friction band; no alarm for that
    d = np.linalg.norm([s.step.force_difference_n for s in snaps[500:]], axis=1)
    assert d.max() < 20.0 and not any(s.step.force_drift for s in snaps), d.max()
    arm.set_world(ExternalForce((0.0, 0.0, 0.0)))
    _run(loop, 500)
    arm.drift_ft_bias((0.0, 0.0, 30.0))  # the gauge drifts by 30 N: the currents see no force
    snaps = _run(loop, 400)
    first = next(i for i, s in enumerate(snaps) if s.step.force_drift)
    assert 150 <= first <= 300, first  # 0.2 s after the difference crosses the threshold (filter lag before)
    assert any("force estimates disagree" in n for n in snaps[-1].step.notes)
    assert snaps[-1].step.force_difference_n is not None and abs(snaps[-1].step.force_difference_n[2]) > 8.0


def test_without_cross_check_the_step_has_no_difference() -> None:
    _, loop = _loop(ControllerConfig())
    snap = _run(loop, 10)[-1]
    assert snap.step.force_difference_n is None and not snap.step.force_drift
    with pytest.raises(ValueError, match="cross_check"):
        ControllerConfig(cross_check="yes")  # type: ignore[arg-type]


def test_with_contact_detection_on_a_sudden_sensor_drift_stops_the_arm() -> None:
    """A 30 N jump of the gauge's bias: the currents see torque the sensor's reading does not explain, which the
    contact detector cannot tell from a contact off the hand; it stops the arm (README, "Whole-arm contact")."""
    arm, loop = _loop(ControllerConfig(cross_check=True))
    _run(loop, 800)
    arm.drift_ft_bias((0.0, 0.0, 30.0))
    snaps = _run(loop, 200)
    hit = next(i for i, s in enumerate(snaps) if any(f.code == "collision" for f in s.faults))
    assert hit < 60 and snaps[-1].stopped
