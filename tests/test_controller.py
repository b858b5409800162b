"""Controller.step: tracking while inactive, latched faults, bad state, guards, limits, config validation."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from arm_contract import ALL_CHECKS, ContractConfig

from controller import Controller, ControllerConfig
from controller.kinematics import workpartner_arm
from controller.types import ControlRequest, ModeCommand
from hardware.base import Fault, frozen_array
from hardware.description import simpartner_description, workpartner_description
from hardware.ideal import IdealArm

DT = 0.001
FOLLOW = ControlRequest(mode=ModeCommand("follow"))


def _setup(config: ControllerConfig | None = None, enable: bool = True):
    arm = workpartner_arm()
    ideal = IdealArm(arm.description, control_period_s=DT)
    ctl = Controller(arm, config)
    if enable:
        ideal.enable()
    return arm, ideal, ctl


def _run(ideal: IdealArm, ctl: Controller, n: int, request: ControlRequest | None = None):
    steps = []
    for k in range(n):
        s = ctl.step(ideal.read(), request if k == 0 else None, DT)
        ideal.command(s.q_cmd_rad)
        steps.append(s)
    return steps


def test_step_fills_every_field() -> None:
    arm, ideal, ctl = _setup()
    s = _run(ideal, ctl, 1)[0]
    assert s.q_cmd_rad.shape == (5,) and not s.q_cmd_rad.flags.writeable
    for a in (s.setpoint_m, s.anchor_m, s.ee_position_m, s.force_n):
        assert a.shape == (3,) and not a.flags.writeable
    np.testing.assert_allclose(s.ee_position_m, arm.position(arm.home_q_rad), atol=1e-12)
    assert s.mode == ctl.mode and s.gains == ctl.gains and s.faults == () and s.notes == ()


def test_disabled_tracks_the_measured_pose_and_enabling_does_not_jump() -> None:
    _arm, ideal, ctl = _setup(enable=False)
    _run(ideal, ctl, 60, FOLLOW)  # tare
    ideal.set_external_force((0.0, 30.0, 0.0))
    for s in _run(ideal, ctl, 100):
        np.testing.assert_array_equal(s.q_cmd_rad, ideal.read().q_rad)
        np.testing.assert_array_equal(s.setpoint_m, s.ee_position_m)
        np.testing.assert_array_equal(s.anchor_m, s.ee_position_m)
    ideal.set_external_force((0.0, 0.0, 0.0))
    _run(ideal, ctl, 300)  # let the force filter decay
    q_before = ideal.read().q_rad.copy()
    ideal.enable()
    s = _run(ideal, ctl, 1)[0]
    assert np.max(np.abs(s.q_cmd_rad - q_before)) < 1e-9  # the 30 N seen while disabled left no trace


def test_stopped_or_arm_fault_tracks() -> None:
    _arm, ideal, ctl = _setup()
    _run(ideal, ctl, 60, FOLLOW)
    ideal.set_external_force((20.0, 0.0, 0.0))
    ideal.stop()
    s = _run(ideal, ctl, 50)[-1]
    np.testing.assert_array_equal(s.q_cmd_rad, ideal.read().q_rad)
    ideal.reset()
    ideal.inject_fault(Fault("drive_fault", "joint 2 over-current", 0.1))
    s = _run(ideal, ctl, 50)[-1]
    np.testing.assert_array_equal(s.setpoint_m, s.ee_position_m)


def test_force_limit_latches_and_reset_reanchors() -> None:
    _arm, ideal, ctl = _setup()
    _run(ideal, ctl, 60, FOLLOW)
    ideal.set_external_force((0.0, 0.0, -200.0))
    steps = _run(ideal, ctl, 200)
    latched = [s for s in steps if s.faults]
    assert latched, "force over the limit must latch"
    f = latched[0].faults[0]
    assert f.code == "force_limit" and f.source == "controller" and "N over the limit 150" in f.message
    value = float(f.message.split()[1])
    assert value > 150.0
    q_hold = latched[0].q_cmd_rad
    ideal.set_external_force((0.0, 0.0, 0.0))
    after = _run(ideal, ctl, 300)[-1]
    assert after.faults == ctl.faults != ()  # stays latched without a reset
    assert np.max(np.abs(after.q_cmd_rad - q_hold)) < 0.01
    ctl.reset()
    s = _run(ideal, ctl, 1)[0]
    assert s.faults == () and ctl.faults == ()
    np.testing.assert_allclose(s.anchor_m, s.ee_position_m, atol=1e-12)


@pytest.mark.parametrize("field", ["q_rad", "current_a", "wrench", "dq_rad_s"])
def test_non_finite_state_latches_bad_state_without_nan_in_q_cmd(field: str) -> None:
    _arm, ideal, ctl = _setup()
    good = _run(ideal, ctl, 60, FOLLOW)[-1]
    st = ideal.read()
    bad = np.array(getattr(st, field), dtype=float)
    bad[1] = math.nan
    s = ctl.step(dataclasses.replace(st, **{field: frozen_array(bad)}), None, DT)
    assert np.all(np.isfinite(s.q_cmd_rad)) and np.all(np.isfinite(s.setpoint_m))
    np.testing.assert_allclose(s.q_cmd_rad, good.q_cmd_rad, atol=1e-12)
    assert [f.code for f in s.faults] == ["bad_state"] and field in s.faults[0].message
    s2 = ctl.step(ideal.read(), None, DT)  # a good state later: still latched, tracking
    assert s2.faults and np.array_equal(s2.q_cmd_rad, ideal.read().q_rad)


def test_workspace_guard_keeps_previous_setpoint_with_a_note() -> None:
    arm, ideal, ctl = _setup()
    _run(ideal, ctl, 60, FOLLOW)
    ideal.set_external_force((25.0, 0.0, 0.0))
    steps = _run(ideal, ctl, 3000)
    reach = arm.description.max_reach_m - ctl.config.workspace_margin_m
    assert all(np.linalg.norm(s.setpoint_m) <= reach + 1e-9 for s in steps)
    refused = [s for s in steps if any("beyond reach" in n for n in s.notes)]
    assert refused and any("kept the previous set-point" in n for n in refused[-1].notes)
    assert np.linalg.norm(steps[-1].ee_position_m) > reach - 0.01  # it did go out to the edge


def test_speed_limits_per_tick() -> None:
    arm, ideal, ctl = _setup()
    _run(ideal, ctl, 60, FOLLOW)
    ideal.set_external_force((-50.0, 50.0, 50.0))  # 87 N: under the 100 N hand threshold of contact detection
    steps = _run(ideal, ctl, 800)
    for a, b in itertools.pairwise(steps):
        assert np.all(np.abs(b.q_cmd_rad - a.q_cmd_rad) <= 0.9 * arm.max_speed_rad_s * DT + 1e-12)
        assert np.linalg.norm(b.setpoint_m - a.setpoint_m) <= 0.25 * DT + 1e-9
    assert np.linalg.norm(steps[-1].ee_position_m - steps[0].ee_position_m) > 0.05


def test_current_force_source_follows_a_push() -> None:
    # The ideal arm's currents carry the torque that accelerates the joints (17 kg m^2 of rotor on the
    # shoulder): the momentum observer must take it out, or the estimate fights the motion.
    _arm, ideal, ctl = _setup(ControllerConfig(force_source="current"))
    p0 = _run(ideal, ctl, 400, FOLLOW)[-1].ee_position_m  # past current_settle_s after enable
    ideal.set_external_force((0.0, 0.0, 30.0))
    s = _run(ideal, ctl, 400)[-1]
    assert s.force_detectable and s.ee_position_m[2] - p0[2] > 0.02
    ideal.set_external_force((0.0, 0.0, 0.0))
    released = _run(ideal, ctl, 400)[-1]
    end = _run(ideal, ctl, 400)[-1]
    np.testing.assert_allclose(end.ee_position_m, released.ee_position_m, atol=1e-4)  # stays where released


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"force_source": "magic"}, "force_source"),
        ({"force_limit_n": -1.0}, "force_limit_n"),
        ({"max_speed_m_s": math.nan}, "max_speed_m_s"),
        ({"max_offset_m": math.inf}, "max_offset_m"),
        ({"deadband_n": -0.1}, "deadband_n"),
        ({"ik_max_iterations": 2.5}, "ik_max_iterations"),
        ({"law": "pid"}, "law"),
        ({"joint_speed_fraction": 1.5}, "joint_speed_fraction"),
    ],
)
def test_config_bad_parameters_raise_naming_them(kwargs, name) -> None:
    with pytest.raises(ValueError, match=name):
        ControllerConfig(**kwargs)


def test_bad_dt_or_request_changes_nothing() -> None:
    _arm, ideal, ctl = _setup()
    _run(ideal, ctl, 60)
    st = ideal.read()
    with pytest.raises(ValueError, match="dt_s"):
        ctl.step(st, FOLLOW, math.nan)
    with pytest.raises(ValueError, match="request"):
        ctl.step(st, "follow", DT)  # type: ignore[arg-type]
    assert ctl.mode.mode == "hold"
    with pytest.raises(ValueError, match="mode"):
        ModeCommand("dance")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="axis"):
        ModeCommand("adapt", "w")  # type: ignore[arg-type]


def test_stiffness_only_law_gives_f_over_k_in_hold() -> None:
    _arm, ideal, ctl = _setup(ControllerConfig(law="stiffness", deadband_n=0.0))
    p0 = _run(ideal, ctl, 60)[-1].ee_position_m
    ideal.set_external_force((0.0, 30.0, 0.0))
    s = _run(ideal, ctl, 600)[-1]
    K = ctl.gains.stiffness_n_per_m[1]
    assert s.ee_position_m[1] - p0[1] == pytest.approx(30.0 / K, rel=1e-3)


def test_follow_at_100_hz() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description, control_period_s=0.01)
    ctl = Controller(arm)
    ideal.enable()
    for k in range(60):
        s = ctl.step(ideal.read(), FOLLOW if k == 0 else None, 0.01)
        ideal.command(s.q_cmd_rad)
    p0 = s.ee_position_m
    ideal.set_external_force((0.0, -12.0, 0.0))
    for _ in range(100):  # 1 s
        s = ctl.step(ideal.read(), None, 0.01)
        ideal.command(s.q_cmd_rad)
    # D = 100 N s/m, M = 1 kg: (12 N - deadband) / D after the M/D = 10 ms rise, for 1 s
    speed_m_s = (12.0 - ctl.config.deadband_n) / 100.0
    assert s.ee_position_m[1] - p0[1] == pytest.approx(-speed_m_s * (1.0 - 0.01), rel=0.02)


@pytest.mark.parametrize("desc", [workpartner_description(), simpartner_description()], ids=lambda d: d.name)
@pytest.mark.parametrize("check", ALL_CHECKS, ids=lambda c: c.__name__)
def test_ideal_arm_meets_the_arm_contract(check, desc) -> None:
    check(lambda: IdealArm(desc), ContractConfig())
