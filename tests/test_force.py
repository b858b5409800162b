"""Force estimation from the wrist sensor and from motor currents; current calibration (thesis fig. 4.14)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.current_calibration import calibrate_current
from controller.current_force import CurrentForce
from controller.force import SensorForce
from controller.kinematics import workpartner_arm
from hardware.base import ArmState
from hardware.description import Tool
from hardware.ideal import IdealArm

DT = 0.001


def _settle_sensor(est: SensorForce, arm, ideal: IdealArm, n: int, bias: np.ndarray | None = None) -> np.ndarray:
    bias = np.zeros(6) if bias is None else bias
    for _ in range(n):
        st = ideal.read()
        arm.position(st.q_rad)
        R = arm.data.oMf[arm.ee_frame_id].rotation
        est.update(R, st.wrench + bias, DT)
    return est.force_n.copy()


def test_sensor_rotates_to_base_tares_bias_and_compensates_tool_gravity() -> None:
    arm = workpartner_arm(tool=Tool(offset_m=(0.0, 0.0, 0.1), mass_kg=1.2, com_m=(0.0, 0.0, 0.05)))
    ideal = IdealArm(arm.description)
    est = SensorForce(arm, cutoff_hz=30.0, tare_samples=50)
    bias = np.array([3.0, -2.0, 7.0, 0.0, 0.0, 0.0])
    assert np.all(_settle_sensor(est, arm, ideal, 50, bias) == 0.0) and est.taring is False
    ideal.enable()
    ideal.command(np.array([0.6, 0.2, -1.0, 0.9, 1.1]))  # another orientation: the tool weight turns in EE axes
    np.testing.assert_allclose(_settle_sensor(est, arm, ideal, 400, bias), 0.0, atol=1e-9)
    ideal.set_external_force((10.0, -20.0, 5.0))
    np.testing.assert_allclose(_settle_sensor(est, arm, ideal, 400, bias), (10.0, -20.0, 5.0), atol=1e-6)


def test_sensor_lowpass_time_constant() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    est = SensorForce(arm, cutoff_hz=10.0, tare_samples=1)
    _settle_sensor(est, arm, ideal, 1)
    ideal.set_external_force((0.0, 0.0, 10.0))
    tau_s = 1.0 / (2 * np.pi * 10.0)
    f = _settle_sensor(est, arm, ideal, round(tau_s / DT))
    assert f[2] == pytest.approx(10.0 * (1 - np.exp(-round(tau_s / DT) * DT / tau_s)), rel=1e-9)


def _current_estimate(arm, ideal: IdealArm, est: CurrentForce, n: int = 300) -> np.ndarray:
    for _ in range(n):
        st = ideal.read()
        J = arm.jacobian(st.q_rad)
        est.update(st.q_rad, st.dq_rad_s, st.current_a, J, DT)
    return est.force_n.copy()


def test_current_force_above_the_friction_band() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    est = CurrentForce(arm, cutoff_hz=20.0)
    np.testing.assert_allclose(_current_estimate(arm, ideal, est), 0.0, atol=1e-9)
    assert not est.detectable
    ideal.set_external_force((40.0, 0.0, -40.0))
    f = _current_estimate(arm, ideal, est)
    assert est.detectable
    # the static dead zone (Coulomb 1.5 N m at ~0.5 m) biases low by at most a few newtons per axis
    assert np.linalg.norm(f - (40.0, 0.0, -40.0)) < 8.0
    assert f[0] > 30.0 and f[2] < -30.0


def test_small_payload_vanishes_in_the_current_large_one_does_not() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    est = CurrentForce(arm, cutoff_hz=20.0)
    ideal.set_payload(0.25)
    f = _current_estimate(arm, ideal, est)
    assert not est.detectable and np.all(f == 0.0)
    ideal.set_payload(5.0)
    f = _current_estimate(arm, ideal, est)
    assert est.detectable and f[2] == pytest.approx(-5.0 * 9.81, rel=0.15)


def _swing(arm, ideal: IdealArm, est: CurrentForce, seconds: float) -> tuple[np.ndarray, float]:
    """Swing shoulder and elbow (0.3 rad at 1.5 Hz, up to 27 rad/s^2); returns the estimates (n, 3) [N]
    and the largest joint torque [N m] the acceleration alone needed."""
    q0 = ideal.read().q_rad.copy()
    out, tau_acc = [], 0.0
    for i in range(round(seconds / DT)):
        t = (i + 1) * DT
        q = q0.copy()
        q[1:3] += 0.3 * np.sin(2 * np.pi * 1.5 * t) * np.array([1.0, -1.0])
        ideal.command(q)
        st = ideal.read()
        est.update(st.q_rad, st.dq_rad_s, st.current_a, arm.jacobian(st.q_rad), DT)
        out.append(est.force_n.copy())
        ddq = 0.3 * (2 * np.pi * 1.5) ** 2 * abs(np.sin(2 * np.pi * 1.5 * t))
        tau_acc = max(tau_acc, float(arm.mass_matrix(st.q_rad)[1, 1] * ddq))
    return np.array(out), tau_acc


def test_momentum_observer_ignores_the_torque_that_accelerates_the_joints() -> None:
    """The drives' tracking current (rotor inertia: 17 kg m^2 on the shoulder) is not an external force."""
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    ideal.enable()
    est = CurrentForce(arm, observer_gain_per_s=150.0, cutoff_hz=30.0)
    f, tau_acc = _swing(arm, ideal, est, 2.0)
    assert tau_acc > 400.0  # as a force at the hand (~0.5 m), that is ~1 kN
    assert np.abs(f[200:]).max() < 1.0, np.abs(f[200:]).max(axis=0)  # friction-free ideal: only the lag
    ideal.set_external_force((30.0, 0.0, -20.0))
    f, _ = _swing(arm, ideal, est, 1.0)
    np.testing.assert_allclose(f[100:].mean(axis=0), (30.0, 0.0, -20.0), atol=1.0)
    # a step in the external force is seen through the observer's first-order lag 1/K_O and the low-pass
    est.tare()
    ideal.set_external_force((0.0, 0.0, 0.0))
    _swing(arm, ideal, est, 0.3)
    ideal.set_external_force((0.0, 0.0, 20.0))
    f, _ = _swing(arm, ideal, est, 0.1)
    lag_s = 1.0 / 150.0 + 1.0 / (2 * np.pi * 30.0)
    rise = int(np.argmax(f[:, 2] > 20.0 * (1 - np.exp(-1.0)))) * DT
    assert 0.5 * lag_s < rise < 1.5 * lag_s, (rise, lag_s)


def test_calibration_recovers_torque_constants_and_friction_offset() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    q = ideal.read().q_rad
    k_true = np.array([j.torque_per_amp_nm for j in arm.description.joints])
    k_eff = k_true * 0.8  # the arm is 20 % weaker than the data sheet says
    offset_nm = np.array([0.0, 0.9, -0.4, 0.1, 0.0])  # static friction holding part of the load
    samples = []
    for m in (0.0, 1.0, 2.0, 5.0, 10.0):
        ideal.set_payload(m)
        tau = ideal.read().current_a * k_true  # torque the joints need
        samples.append((m, (tau + offset_nm) / k_eff))
    fit = calibrate_current(arm, q, samples)
    assert fit.n_samples == 5
    sensitive = fit.fitted
    assert sensitive[1] and sensitive[2]  # shoulder and elbow feel the payload at home
    np.testing.assert_allclose(fit.torque_per_amp_nm[sensitive], k_eff[sensitive], rtol=1e-9)
    np.testing.assert_allclose(fit.friction_offset_nm[sensitive], offset_nm[sensitive], atol=1e-9)
    np.testing.assert_allclose(fit.r_squared[sensitive], 1.0, atol=1e-12)
    p = np.abs(arm.payload_gravity_torque(q, 1.0))
    assert fit.min_detectable_mass_kg[1] == pytest.approx(0.9 / p[1], rel=1e-6)


def test_bad_parameters_raise_naming_them() -> None:
    arm = workpartner_arm()
    with pytest.raises(ValueError, match="cutoff_hz"):
        SensorForce(arm, cutoff_hz=-1.0)
    for bad in (0.0, -5.0, float("nan"), float("inf"), 1e6):
        with pytest.raises(ValueError, match="observer_gain_per_s"):
            CurrentForce(arm, observer_gain_per_s=bad)
    with pytest.raises(ValueError, match="tare_samples"):
        SensorForce(arm, tare_samples=0)
    with pytest.raises(ValueError, match="torque_per_amp_nm"):
        CurrentForce(arm, torque_per_amp_nm=[0.0] * 5)
    with pytest.raises(ValueError, match="friction_band_nm"):
        CurrentForce(arm, friction_band_nm=[np.nan] * 5)
    with pytest.raises(ValueError, match="samples"):
        calibrate_current(arm, arm.home_q_rad, [(1.0, np.zeros(5))])
    with pytest.raises(ValueError, match="samples"):
        calibrate_current(arm, arm.home_q_rad, [(1.0, np.zeros(5)), (1.0, np.ones(5))])


def test_ideal_arm_statics_are_consistent() -> None:
    arm = workpartner_arm()
    ideal = IdealArm(arm.description)
    ideal.set_external_force((5.0, 6.0, 7.0))
    st: ArmState = ideal.read()
    k = np.array([j.torque_per_amp_nm for j in arm.description.joints])
    J = arm.jacobian(st.q_rad)
    np.testing.assert_allclose(st.current_a * k, arm.gravity_torque(st.q_rad) - J[:3].T @ [5.0, 6.0, 7.0], atol=1e-9)
    R = arm.rotation(st.q_rad)
    np.testing.assert_allclose(R @ st.wrench[:3], (5.0, 6.0, 7.0), atol=1e-12)
