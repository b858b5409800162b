"""Each mode in closed loop with the ideal arm (joints reach the command each tick), at 1 kHz."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from controller import Controller, ControllerConfig
from controller.kinematics import ArmModel, simpartner_arm, workpartner_arm
from controller.modes import DEFAULT_MODE, PRESETS, preset_gains
from controller.types import ControlRequest, Gains, ModeCommand, Step
from hardware.ideal import IdealArm

DT = 0.001


class Loop:
    """arm.read -> controller.step -> arm.command, with an optional environment force law."""

    def __init__(self, arm: ArmModel, config: ControllerConfig | None = None) -> None:
        self.arm = arm
        self.ideal = IdealArm(arm.description, control_period_s=DT)
        self.ctl = Controller(arm, config)
        self.ideal.enable()
        self.last: Step = self.run(60)  # sensor tare with the hand free

    def run(self, n: int, request: ControlRequest | None = None, env: Callable[[np.ndarray], object] | None = None):
        step = None
        for k in range(n):
            if env is not None:
                self.ideal.set_external_force(env(self.arm.position(self.ideal.read().q_rad)))
            step = self.ctl.step(self.ideal.read(), request if k == 0 else None, DT)
            self.ideal.command(step.q_cmd_rad)
        assert step is not None
        self.last = step
        return step


def test_presets_documented_values() -> None:
    assert PRESETS["follow"].stiffness_n_per_m == (0.0, 0.0, 0.0)
    assert min(PRESETS["hold"].stiffness_n_per_m) >= 20000
    assert PRESETS["adapt"].stiffness_n_per_m[0] == 0.0 and min(PRESETS["adapt"].stiffness_n_per_m[1:]) >= 20000
    g = preset_gains(ModeCommand("push", "z", 10.0))
    assert g.stiffness_n_per_m[2] == 0.0 and min(g.stiffness_n_per_m[:2]) >= 20000
    assert DEFAULT_MODE.mode == "hold"


def test_follow_moves_with_the_push_and_stays_when_released() -> None:
    loop = Loop(workpartner_arm())
    p0 = loop.last.ee_position_m.copy()
    loop.run(1, ControlRequest(mode=ModeCommand("follow")))
    loop.ideal.set_external_force((0.0, 15.0, 0.0))
    s = loop.run(500)
    moved = s.ee_position_m - p0
    assert moved[1] > 0.03 and abs(moved[0]) < 2e-3 and abs(moved[2]) < 2e-3
    loop.ideal.set_external_force((0.0, 0.0, 0.0))
    s_rel = loop.run(300)
    s_end = loop.run(500)
    np.testing.assert_allclose(s_end.ee_position_m, s_rel.ee_position_m, atol=1e-4)  # stays where released
    assert s_end.ee_position_m[1] > moved[1] + p0[1] - 1e-9


def test_hold_small_offset_f_over_k_and_springs_back() -> None:
    loop = Loop(workpartner_arm())
    p0 = loop.last.ee_position_m.copy()
    loop.ideal.set_external_force((0.0, 0.0, -32.0))
    s = loop.run(800)
    K = PRESETS["hold"].stiffness_n_per_m[2]
    expected = -(32.0 - ControllerConfig().deadband_n) / K  # the deadband comes off the magnitude
    assert s.ee_position_m[2] - p0[2] == pytest.approx(expected, rel=0.02)
    loop.ideal.set_external_force((0.0, 0.0, 0.0))
    s = loop.run(500)
    np.testing.assert_allclose(s.ee_position_m, p0, atol=1e-6)


def test_adapt_follows_free_axis_holds_others() -> None:
    loop = Loop(workpartner_arm())
    p0 = loop.last.ee_position_m.copy()
    loop.run(1, ControlRequest(mode=ModeCommand("adapt", "y")))
    loop.ideal.set_external_force((20.0, 20.0, 20.0))
    s = loop.run(500)
    d = s.ee_position_m - p0
    assert d[1] > 0.03
    K = PRESETS["hold"].stiffness_n_per_m[0]
    assert abs(d[0]) < 25.0 / K and abs(d[2]) < 25.0 / K


def test_push_reaches_and_keeps_target_force_against_a_wall() -> None:
    arm = workpartner_arm()
    loop = Loop(arm)
    x_wall = loop.last.ee_position_m[0] + 0.02
    k_wall = 20000.0

    def wall(p: np.ndarray) -> tuple[float, float, float]:
        return (-k_wall * max(0.0, p[0] - x_wall), 0.0, 0.0)

    loop.run(1, ControlRequest(mode=ModeCommand("push", "x", 10.0)), env=wall)
    s = loop.run(2500, env=wall)
    contact = -wall(s.ee_position_m)[0]
    assert contact == pytest.approx(10.0, rel=0.03)
    assert s.force_n[0] == pytest.approx(-10.0, rel=0.03)
    s2 = loop.run(500, env=wall)
    assert -wall(s2.ee_position_m)[0] == pytest.approx(10.0, rel=0.03)  # kept there


def test_mode_switch_reanchors_without_jump() -> None:
    loop = Loop(workpartner_arm())
    loop.run(1, ControlRequest(mode=ModeCommand("follow")))
    loop.ideal.set_external_force((10.0, 0.0, 0.0))
    before = loop.run(300)
    s = loop.run(1, ControlRequest(mode=ModeCommand("hold")))
    # anchored at the measured pose (where the last command put the ideal arm): no jump
    np.testing.assert_allclose(s.anchor_m, loop.arm.position(before.q_cmd_rad), atol=1e-12)
    assert np.linalg.norm(s.setpoint_m - s.anchor_m) < 1e-5  # one tick of the hold law
    assert np.max(np.abs(s.q_cmd_rad - before.q_cmd_rad)) < 1e-3
    assert s.gains == PRESETS["hold"]


def test_gain_change_mid_push_is_bumpless() -> None:
    loop = Loop(workpartner_arm())
    loop.run(1, ControlRequest(mode=ModeCommand("follow")))
    loop.ideal.set_external_force((10.0, 0.0, 0.0))
    a = loop.run(200)
    b = loop.run(1, ControlRequest(gains=Gains((5.0,) * 3, (400.0,) * 3, (0.0,) * 3)))
    assert np.linalg.norm(b.setpoint_m - a.setpoint_m) < 0.25 * DT + 1e-12
    np.testing.assert_array_equal(b.anchor_m, a.anchor_m)


def test_planar_arm_holds_its_non_task_axis() -> None:
    arm = simpartner_arm()
    loop = Loop(arm)
    loop.run(1, ControlRequest(mode=ModeCommand("follow")))
    loop.ideal.set_external_force((10.0, 10.0, 30.0))
    s = loop.run(400)
    assert s.setpoint_m[2] == 0.0 and s.ee_position_m[2] == pytest.approx(0.0, abs=1e-12)
    assert s.ee_position_m[0] != pytest.approx(loop.ideal.read().q_rad[0])  # it did move in the plane
