"""Physics of the simulated arm: energy, gravity, payload current, friction, stops, world forces, states."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from hardware.base import ArmError
from hardware.description import ArmDescription, simpartner_description, workpartner_description
from hardware.model import build_pinocchio_arm
from hardware.sim import SimArm
from hardware.sim.arm import FOLLOWING_ERROR_RAD, QUICK_STOP_S
from hardware.sim.dynamics import RigidArm
from hardware.sim.forces import WorldForces
from hardware.world import ExternalForce, HandSpring, Payload, SimWorld, Wall

ARMS: dict[str, Callable[[], ArmDescription]] = {
    "workpartner": workpartner_description,
    "simpartner": simpartner_description,
}
PAYLOAD_KG = 3.11


def _hold_torque(desc: ArmDescription, q: np.ndarray, payload_kg: float) -> np.ndarray:
    """Joint torques holding the arm and a point payload at rest, from the plain pinocchio model [N m]."""
    pa = build_pinocchio_arm(desc)
    data = pa.model.createData()
    g = pin.rnea(pa.model, data, q, np.zeros(desc.nq), np.zeros(desc.nq))
    J = pin.computeFrameJacobian(pa.model, data, q, pa.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
    weight = payload_kg * np.array(desc.gravity_m_s2)
    return np.asarray(g - J.T @ weight)


def _mean_current(arm: SimArm, q: np.ndarray, seconds: float) -> np.ndarray:
    ticks = round(seconds / 0.001)
    total = np.zeros(arm.description.nq)
    for _ in range(ticks):
        arm.command(q)
        total += arm.read().current_a
    return total / ticks


def _torque_per_amp(desc: ArmDescription) -> np.ndarray:
    return np.array([j.torque_per_amp_nm for j in desc.joints])


# --- bare dynamics ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ARMS))
def test_bare_dynamics_conserve_energy_over_10_s(name: str) -> None:
    """Drives off, friction and stops off: |E - E0| under 1 % of the energy exchanged (peak kinetic)."""
    desc = ARMS[name]()
    dyn = RigidArm(desc, friction=False, stops=False)
    dyn.set_payload(PAYLOAD_KG)
    q0 = np.array(desc.home_q_rad) + 0.3
    dyn.set_state(q0, np.full(desc.nq, 0.2))
    e0 = dyn.energy_j()
    worst, peak_kinetic = 0.0, 0.0
    zero = np.zeros(desc.nq)
    for k in range(20000):  # 10 s at 0.5 ms
        dyn.step(zero, 0.0005)
        if k % 20 == 0:
            worst = max(worst, abs(dyn.energy_j() - e0))
            peak_kinetic = max(peak_kinetic, 0.5 * float(dyn.v @ dyn.mass_matrix(dyn.q) @ dyn.v))
    assert peak_kinetic > 5.0, "the arm must swing for the test to mean something"
    assert worst <= 0.01 * peak_kinetic, f"energy drift {worst:.4f} J of {peak_kinetic:.2f} J exchanged"
    assert float(np.max(np.abs(dyn.q - q0))) > 1.0, "the arm should have swung far"


@pytest.mark.parametrize("name", sorted(ARMS))
def test_gravity_torque_at_rest_equals_rnea(name: str) -> None:
    desc = ARMS[name]()
    dyn = RigidArm(desc)
    rng = np.random.default_rng(5)
    lo, hi = dyn.q_min, dyn.q_max
    for _ in range(5):
        q = rng.uniform(lo, hi)
        np.testing.assert_allclose(dyn.gravity_torque(q), _hold_torque(desc, q, 0.0), atol=1e-9)
    dyn.set_payload(PAYLOAD_KG)
    q = rng.uniform(lo, hi)
    np.testing.assert_allclose(dyn.gravity_torque(q), _hold_torque(desc, q, PAYLOAD_KG), atol=1e-9)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_rnea_torque_holds_the_bare_arm_still(name: str) -> None:
    """Applying exactly pinocchio's gravity torque (with payload) leaves the frictionless arm at rest."""
    desc = ARMS[name]()
    dyn = RigidArm(desc, friction=False)
    dyn.set_payload(PAYLOAD_KG)
    q0 = np.array(desc.home_q_rad)
    dyn.set_state(q0)
    tau = _hold_torque(desc, q0, PAYLOAD_KG)
    for _ in range(2000):
        dyn.step(tau, 0.0005)
    assert float(np.max(np.abs(dyn.q - q0))) < 1e-9
    # 1 % less torque and it falls.
    for _ in range(2000):
        dyn.step(0.99 * tau, 0.0005)
    assert float(np.max(np.abs(dyn.q - q0))) > 1e-4


def test_hard_stop_holds_against_a_push() -> None:
    """SimPartner shoulder pushed 200 N m into its lower stop settles at the stop's spring deflection."""
    desc = simpartner_description()
    dyn = RigidArm(desc, friction=False)
    q_min = desc.joints[0].q_min_rad
    dyn.set_state(np.array([q_min + 0.01, 0.5]))
    push = 200.0
    max_over = 0.0
    for _ in range(8000):  # 4 s
        tau = dyn.gravity_torque(dyn.q)
        tau[0] -= push
        tau[1] -= 50.0 * dyn.v[1]
        dyn.step(tau, 0.0005)
        max_over = max(max_over, q_min - dyn.q[0])
    assert abs(dyn.v[0]) < 1e-4
    expected = push / dyn.k_stop[0]
    assert abs((q_min - dyn.q[0]) - expected) < 0.02 * expected, (q_min - dyn.q[0], expected)
    assert max_over < np.radians(0.5), f"stop overshoot {np.degrees(max_over):.3f} deg"
    assert dyn.stop_nm[0] == pytest.approx(push, rel=0.02)


def test_hard_stop_only_pushes_out() -> None:
    """Inside the limits the stop torque is zero; leaving the stop fast it never pulls the joint back."""
    desc = simpartner_description()
    dyn = RigidArm(desc, friction=False)
    q_min = desc.joints[0].q_min_rad
    dyn.set_state(np.array([q_min - 1e-4, 0.5]), np.array([5.0, 0.0]))
    dyn.step(np.zeros(2), 0.0005)
    assert dyn.stop_nm[0] >= 0.0
    dyn.set_state(np.array([0.0, 0.5]))
    dyn.step(np.zeros(2), 0.0005)
    assert np.all(dyn.stop_nm == 0.0)


# --- drives, currents, friction ----------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(ARMS))
def test_held_payload_draws_the_gravity_current(name: str) -> None:
    """3.11 kg held at home: mean active current = holding torque / (N eta k_t), within the friction band."""
    desc = ARMS[name]()
    arm = SimArm(desc, seed=3)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    empty = _mean_current(arm, q0, 1.0)
    arm.set_world(Payload(PAYLOAD_KG))
    _mean_current(arm, q0, 1.0)  # settle
    loaded = _mean_current(arm, q0, 1.0)
    kt = _torque_per_amp(desc)
    expected = _hold_torque(desc, q0, PAYLOAD_KG) / kt
    band = np.array([j.static_friction_nm for j in desc.joints]) / kt  # rest: anywhere within breakaway
    margin = band + 0.01  # friction band + readout noise/quantisation of a 1 s mean
    assert np.all(np.abs(loaded - expected) <= margin), (loaded, expected, band)
    # The payload's share is far outside the band on the shoulder: the test can tell.
    payload_share = (expected - _hold_torque(desc, q0, 0.0) / kt)[1 if name == "workpartner" else 0]
    assert abs(payload_share) > 4 * band[0]
    np.testing.assert_allclose(arm.read().q_rad, q0, atol=2e-5)
    assert abs((loaded - empty)[1 if name == "workpartner" else 0]) > 0.3


def test_stiction_makes_the_held_current_depend_on_the_approach() -> None:
    """Coming to the same pose from above or below leaves different currents, both inside the band."""
    desc = workpartner_description()
    q0 = np.array(desc.home_q_rad)
    currents = []
    for side in (+1.0, -1.0):
        arm = SimArm(desc, seed=4)
        arm.enable()
        start = q0 + side * 0.05
        for k in range(1, 1001):
            arm.command(q0 + (start - q0) * k / 1000)
        for k in range(1, 1001):
            arm.command(start + (q0 - start) * k / 1000)
        _mean_current(arm, q0, 0.2)  # the stop's deceleration transient
        currents.append(_mean_current(arm, q0, 1.0))
    kt = _torque_per_amp(desc)
    band = np.array([j.static_friction_nm for j in desc.joints]) / kt  # rest: anywhere within breakaway
    expected = _hold_torque(desc, q0, 0.0) / kt
    for c in currents:
        assert np.all(np.abs(c - expected) <= band + 0.01)
    assert abs(currents[0][1] - currents[1][1]) > 0.01, "stiction should leave a history-dependent current"


def test_current_readout_is_noisy_and_quantised_per_mille() -> None:
    desc = workpartner_description()
    arm = SimArm(desc, seed=9)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    for _ in range(300):  # the hold current winds up first
        arm.command(q0)
    samples = []
    for _ in range(500):
        arm.command(q0)
        samples.append(arm.read().current_a.copy())
    s = np.array(samples)
    lsb = desc.joints[0].rated_current_a * 1e-3
    np.testing.assert_allclose(s / lsb, np.round(s / lsb), atol=1e-9)
    std = s.std(axis=0)
    assert np.all((std > 0.02) & (std < 0.05)), std


def test_speed_limit_is_respected() -> None:
    desc = workpartner_description()
    arm = SimArm(desc)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    target = q0 + np.array([0.5, 0.3, -0.3, 0.5, 0.5])
    vmax = np.array([j.max_speed_rad_s for j in desc.joints])
    worst = 0.0
    for _ in range(1500):
        arm.command(target)
        worst = max(worst, float(np.max(np.abs(arm.read().dq_rad_s) / vmax)))
    assert 0.9 < worst < 1.0, f"peak speed {worst:.3f} of the limit"
    assert arm.read().faults == ()


def test_setpoint_beyond_a_limit_is_clamped_by_the_drive() -> None:
    desc = workpartner_description()
    arm = SimArm(desc)
    arm.enable()
    q = arm.read().q_rad.copy()
    q_max = desc.joints[2].q_max_rad  # elbow, +10 deg
    target = q.copy()
    target[2] = q_max + 0.5
    for _ in range(5000):
        arm.command(target)
    s = arm.read()
    assert s.faults == () and s.enabled
    assert abs(s.q_rad[2] - q_max) < 1e-4


def test_large_control_period_uses_fine_substeps_and_still_holds() -> None:
    """A 4 ms CAN period: physics still steps at <= 0.5 ms; the payload hold and a ramp work."""
    desc = workpartner_description()
    arm = SimArm(desc, control_period_s=0.004, substeps=1)
    assert arm._dt <= 0.0005 + 1e-12
    arm.enable()
    arm.set_world(Payload(PAYLOAD_KG))
    q0 = arm.read().q_rad.copy()
    for _ in range(500):
        arm.command(q0)
    assert arm.sim_time_s == pytest.approx(2.0)
    assert arm.read().t_s == pytest.approx(2.0)
    np.testing.assert_allclose(arm.read().q_rad, q0, atol=2e-5)
    target = q0 + 0.02
    for k in range(1, 126):
        arm.command(q0 + (target - q0) * k / 125)
    for _ in range(125):
        arm.command(target)
    np.testing.assert_allclose(arm.read().q_rad, target, atol=1e-4)


# --- world forces --------------------------------------------------------------------------------------


def test_wall_pushes_back_with_its_stiffness() -> None:
    desc = workpartner_description()
    arm = SimArm(desc, seed=2)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    arm.command(q0)
    p0 = arm.hand_position_m().copy()
    arm.set_world(Wall(enabled=True, point_m=tuple(p0 - np.array([0.002, 0.0, 0.0])), normal=(1, 0, 0)))
    for _ in range(1500):
        arm.command(q0)
    p = arm.hand_position_m()
    depth = p[0] - (p0[0] - 0.002)
    f = arm.contact_force_n()
    np.testing.assert_allclose(f, [-5000.0 * depth, 0.0, 0.0], atol=0.05)  # at rest: spring only
    assert f[0] == pytest.approx(-10.0, rel=0.05)  # stiff drives: the hand barely gives
    np.testing.assert_allclose(arm.applied_force_n(), f)
    R = build_pinocchio_arm(desc)
    data = R.model.createData()
    pin.framesForwardKinematics(R.model, data, arm.read().q_rad)
    sensed_base = data.oMf[R.ee_frame_id].rotation @ np.asarray(arm.read().wrench)[:3]
    np.testing.assert_allclose(sensed_base, f, atol=0.6)  # noise 0.1 N + bias <= 0.15 N per axis


def test_wall_only_pushes_and_is_silent_outside() -> None:
    gravity = np.array([0.0, 0.0, -9.81])
    wf = WorldForces(
        SimWorld(wall=Wall(enabled=True, point_m=(0.5, 0, 0), stiffness_n_per_m=5000.0, damping_ns_per_m=50.0)), gravity
    )
    assert wf.wall(np.array([0.49, 0.0, 0.0]), np.zeros(3)) is None
    inside = np.array([0.501, 0.0, 0.0])
    f = wf.wall(inside, np.zeros(3))
    assert f is not None
    np.testing.assert_allclose(f, [-5.0, 0.0, 0.0])
    f = wf.wall(inside, np.array([-1.0, 0.0, 0.0]))  # leaving fast: damping would pull, the wall does not
    assert f is not None
    np.testing.assert_allclose(f, np.zeros(3))


def test_push_profile_and_hand_spring() -> None:
    desc = simpartner_description()
    arm = SimArm(desc)
    arm.set_world(ExternalForce(force_n=(10.0, 0.0, 0.0), start_s=0.1, duration_s=0.2))
    seen = []
    for _ in range(400):
        arm.command(arm.read().q_rad)
        seen.append((arm.t_s, arm.applied_force_n()[0]))
    on = [f for t, f in seen if 0.1 + 1e-9 < t < 0.3 - 1e-9]
    off = [f for t, f in seen if t < 0.1 - 1e-9 or t > 0.3 + 1e-9]
    assert on and all(f == 10.0 for f in on)
    assert off and all(f == 0.0 for f in off)
    # A spring toward a point 5 cm away (disabled arm: brakes hold, hand at rest).
    p = arm.hand_position_m().copy()
    arm.set_world(ExternalForce())
    arm.set_world(HandSpring(target_m=tuple(p + np.array([0.05, 0.0, 0.0])), stiffness_n_per_m=200.0))
    arm.command(arm.read().q_rad)
    np.testing.assert_allclose(arm.applied_force_n(), [10.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(arm.hand_position_m(), p)


def test_payload_weight_in_the_sensor_and_ground_truth() -> None:
    desc = simpartner_description()
    arm = SimArm(desc, seed=1)
    arm.set_world(Payload(2.0))
    arm.command(arm.read().q_rad)
    np.testing.assert_allclose(arm.applied_force_n(), [0.0, -19.62, 0.0])
    assert arm.world.payload.mass_kg == 2.0
    # SimPartner's hand frame at home: read the sensor back into base axes.
    pa = build_pinocchio_arm(desc)
    data = pa.model.createData()
    pin.framesForwardKinematics(pa.model, data, arm.read().q_rad)
    w = np.asarray(arm.read().wrench)
    np.testing.assert_allclose(data.oMf[pa.ee_frame_id].rotation @ w[:3], [0.0, -19.62, 0.0], atol=0.6)
    assert np.all(np.abs(w[3:]) < 0.03)
    assert SimArm(desc, ft_sensor=False).read().wrench is None


# --- determinism and states -------------------------------------------------------------------------


def _scripted_run(seed: int) -> list[tuple[np.ndarray, ...]]:
    arm = SimArm(workpartner_description(), seed=seed)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    arm.set_world(Payload(1.0))
    arm.set_world(ExternalForce(force_n=(5.0, -3.0, 2.0), start_s=0.05, duration_s=0.1))
    out: list[tuple[np.ndarray, ...]] = []
    for k in range(300):
        arm.command(q0 + 0.0001 * k)
        s = arm.read()
        out.append((s.q_rad, s.dq_rad_s, s.current_a, np.asarray(s.wrench)))
    return out


def test_deterministic_given_a_seed() -> None:
    a, b, c = _scripted_run(7), _scripted_run(7), _scripted_run(8)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)
    # The physics does not depend on the seed; the readout noise does.
    np.testing.assert_array_equal(a[-1][0], c[-1][0])
    assert not np.array_equal(a[-1][2], c[-1][2])
    assert not np.array_equal(a[-1][3], c[-1][3])


def test_quick_stop_decelerates_then_brakes_and_latches() -> None:
    desc = workpartner_description()
    arm = SimArm(desc)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    far = q0 + 0.5
    for _ in range(300):  # moving at full speed
        arm.command(far)
    moving = arm.read().dq_rad_s.copy()
    assert np.max(np.abs(moving)) > 0.1
    q_stop = arm.read().q_rad.copy()
    arm.stop()
    for _ in range(round((QUICK_STOP_S + 0.05) / 0.001)):
        arm.command(far)
    s = arm.read()
    assert s.stopped and not s.enabled
    assert np.all(s.dq_rad_s == 0.0), "brakes engaged after the deceleration"
    vmax = np.array([j.max_speed_rad_s for j in desc.joints])
    travel = np.abs(s.q_rad - q_stop)
    assert np.all(travel <= 0.6 * vmax * QUICK_STOP_S + 1e-4), travel  # decelerated, not run on
    assert np.all(np.abs(s.current_a) < 0.15), "power stage off: readout noise only"
    with pytest.raises(ArmError):
        arm.enable()
    arm.reset()
    s = arm.read()
    assert not s.stopped and not s.enabled
    arm.enable()
    assert arm.read().enabled


def test_following_error_faults_holds_and_needs_reset() -> None:
    """A stiff wall blocks the hand while the set-point keeps going: the drive faults and brakes."""
    desc = workpartner_description()
    arm = SimArm(desc)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    arm.command(q0)
    p0 = arm.hand_position_m().copy()
    arm.set_world(
        Wall(
            enabled=True,
            point_m=tuple(p0 + np.array([0.0, 0.0, -0.005])),
            normal=(0, 0, -1),
            stiffness_n_per_m=1e6,
            damping_ns_per_m=1e3,
        )
    )
    target = q0.copy()
    target[1] += 0.3  # shoulder down, into the floor-like wall
    for _ in range(3000):
        arm.command(target)
        if arm.read().faults:
            break
    s = arm.read()
    assert [f.code for f in s.faults] == ["following_error"]
    assert "shoulder_pitch" in s.faults[0].message
    err = float(s.faults[0].message.split("error ")[1].split(" rad")[0])
    assert abs(err) >= FOLLOWING_ERROR_RAD
    assert not s.enabled
    q_fault = s.q_rad.copy()
    for _ in range(200):
        arm.command(target)
    np.testing.assert_array_equal(arm.read().q_rad, q_fault)
    with pytest.raises(ArmError, match="following_error"):
        arm.enable()
    arm.reset()
    s = arm.read()
    assert s.faults == () and not s.enabled and not s.stopped


def test_bad_arguments_raise_value_error() -> None:
    desc = simpartner_description()
    with pytest.raises(ValueError, match="control_period_s"):
        SimArm(desc, control_period_s=0.0)
    with pytest.raises(ValueError, match="substeps"):
        SimArm(desc, substeps=0)
    with pytest.raises(ValueError, match="q0_rad"):
        SimArm(desc, q0_rad=np.array([10.0, 0.0]))
    arm = SimArm(desc)
    with pytest.raises(ValueError, match="cmd"):
        arm.set_world("wall")  # type: ignore[arg-type]
    t = arm.t_s
    with pytest.raises(ValueError, match="q_rad"):
        arm.command(np.array([0.0, np.nan]))
    assert arm.t_s == t


def test_wall_normal_any_nonzero_vector_is_normalised_the_zero_vector_refused() -> None:
    """The API's schema says 'not all zeros'; everything else it allows must be accepted (schemathesis)."""
    assert Wall(True, (0.6, 0.0, 0.0), (5e-324, 0.0, -5e-324)).normal == pytest.approx((2**-0.5, 0.0, -(2**-0.5)))
    assert Wall(True, (0.6, 0.0, 0.0), (0.0, -0.3, 0.0)).normal == (0.0, -1.0, 0.0)
    with pytest.raises(ValueError, match="normal"):
        Wall(True, (0.6, 0.0, 0.0), (0.0, -0.0, 0.0))


def test_velocity_readout_is_the_encoder_difference_over_the_last_sub_step() -> None:
    """The drive's velocity estimate: whole encoder counts per 0.5 ms sub-step, near the true velocity."""
    desc = workpartner_description()
    arm = SimArm(desc, seed=2)
    arm.enable()
    q0 = arm.read().q_rad.copy()
    dt_sub = 0.001 / 2
    counts = np.array([j.counts_per_rad for j in desc.joints])
    for k in range(1, 300):
        arm.command(q0 + 0.1 * (k * 0.001) * np.array([1.0, -1.0, 1.0, 1.0, 1.0]))  # 0.1 rad/s ramps
    dq = arm.read().dq_rad_s
    steps = dq * dt_sub * counts
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # whole counts per sub-step
    np.testing.assert_allclose(np.abs(dq), 0.1, atol=1.0 / (dt_sub * counts.min()) + 0.005)
    arm.disable()
    assert np.all(arm.read().dq_rad_s == 0.0)


def test_i2t_folds_a_blocked_drive_back_to_its_rated_current_and_restores_the_peak() -> None:
    """WHI-5/60: 10 A peak for I2T_PEAK_S (3 s), then 5 A continuous until the I^2t integral has halved."""
    from hardware.sim.drive import I2T_PEAK_S, DriveBank

    desc = workpartner_description()
    drives = DriveBank(desc, RigidArm(desc).inertia_diag)
    q = np.array(desc.home_q_rad, dtype=float)
    zero = np.zeros(desc.nq)
    drives.hold(q)
    drives.ref[1] += 0.05  # the shoulder is blocked 50 mrad short of its reference
    drives.ref_start[:] = drives.ref
    dt = 0.0005
    currents = []
    for _ in range(round((I2T_PEAK_S + 1.0) / dt)):
        drives.update(q, zero, 1.0, dt)
        currents.append(abs(drives.current_a[1]))
    i_peak, i_rated = desc.joints[1].peak_current_a, desc.joints[1].rated_current_a
    at = np.array(currents)
    assert np.all(at[: round((I2T_PEAK_S - 0.05) / dt)] == pytest.approx(i_peak))
    assert np.all(at[round((I2T_PEAK_S + 0.05) / dt) :] == pytest.approx(i_rated))
    assert drives.folded[1] and not drives.folded[0]
    drives.hold(q)  # unblocked: no current, the drive cools at I_rated^2 per second
    cool_s = 0.5 * drives.i2t_budget[1] / i_rated**2
    for _ in range(round((cool_s - 0.1) / dt)):
        drives.update(q, zero, 1.0, dt)
    assert drives.limit_a[1] == i_rated
    for _ in range(round(0.2 / dt)):
        drives.update(q, zero, 1.0, dt)
    assert drives.limit_a[1] == i_peak and not drives.folded.any()


def test_a_joint_breaks_away_above_its_sliding_friction() -> None:
    """Stiction: the yaw joint (no gravity) stays put under a torque ramp until the breakaway level, then slides
    with the friction falling to the Coulomb level."""
    desc = workpartner_description()
    dyn = RigidArm(desc, stops=False)
    j = desc.joints[0]
    dt, start_q = 0.0005, dyn.q[0]
    moved_at = None
    for k in range(8000):  # 0 -> 1.6 x breakaway over 4 s
        tau = np.zeros(desc.nq)
        tau[0] = 1.6 * j.static_friction_nm * k / 8000
        dyn.step(tau + dyn.gravity_torque(dyn.q), dt)
        if moved_at is None and abs(dyn.q[0] - start_q) > 1e-4:
            moved_at = tau[0]
    assert moved_at is not None
    assert 0.95 * j.static_friction_nm <= moved_at <= 1.1 * j.static_friction_nm, (moved_at, j.static_friction_nm)
    assert j.static_friction_nm > 1.2 * j.coulomb_friction_nm
    sliding = dyn.friction_nm[0] - j.viscous_friction_nm_s_per_rad * dyn.v[0]
    assert sliding == pytest.approx(j.coulomb_friction_nm, rel=0.05)


def test_rest_hysteresis_spans_the_coulomb_band() -> None:
    """Held still after coming from below or above, the shoulder holds gravity +- about its Coulomb friction."""
    desc = workpartner_description()
    q0 = np.array(desc.home_q_rad)
    held = []
    for side in (+1.0, -1.0):
        arm = SimArm(desc, seed=5)
        arm.enable()
        start = q0 + side * 0.03
        for k in range(1, 301):
            arm.command(q0 + (start - q0) * k / 300)
        for k in range(1, 501):
            arm.command(start + (q0 - start) * k / 500)
        _mean_current(arm, q0, 0.2)
        held.append(_mean_current(arm, q0, 0.5)[1] * desc.joints[1].torque_per_amp_nm)
    spread = abs(held[0] - held[1])
    c = desc.joints[1].coulomb_friction_nm
    assert 1.5 * c <= spread <= 2.0 * desc.joints[1].static_friction_nm, (held, c)
