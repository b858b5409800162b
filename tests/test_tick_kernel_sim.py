"""The simulated arm's C kernel (hardware/sim/_kernel.c) against the Python law it compiles, bit for bit (issue 20).

``DrivePeriod.update`` and ``DynamicsPeriod.step`` run ``hardware.sim._kernel``; their ``*_reference`` methods are
the law as written in Python. Both run from the same state on the same inputs: random joint states across the
drive's regimes (inside and beyond the deadband, saturated current, the speed cap, I^2t fold-back and restore)
and the physics' (friction on and off, joints beyond a hard stop, a stop torque to clear), and every float they
leave (returned or in the state lists) must be the same double (``struct`` bytes, so -0.0 and NaN count).
"""

from __future__ import annotations

import copy
import struct

import numpy as np
import pytest

from hardware.description import workpartner_description
from hardware.sim.drive import DriveBank
from hardware.sim.drive_period import STATE_ROWS as DRIVE_ROWS
from hardware.sim.drive_period import DrivePeriod
from hardware.sim.dynamics import RigidArm
from hardware.sim.dynamics_period import STATE_ROWS as JOINT_ROWS
from hardware.sim.dynamics_period import DynamicsPeriod

CASES = 400


def bits(values: object) -> bytes:
    """The doubles (or bools) of a list / nested lists, as bytes: equal bytes are the same floats bit for bit."""
    if isinstance(values, bool):
        return b"T" if values else b"F"
    if isinstance(values, float):
        return struct.pack("@d", values)
    if isinstance(values, list | tuple):
        return b"[" + b",".join(bits(v) for v in values) + b"]"
    if values is None:
        return b"None"
    raise TypeError(type(values))


def drive_state(period: DrivePeriod) -> bytes:
    return bits([getattr(period, name) for name in DRIVE_ROWS] + [period.folded, period.encoder_rad])


def random_drive(bank: DriveBank, rng: np.random.Generator) -> DrivePeriod:
    n = bank.nq
    period = bank.begin()
    scale = rng.choice([1e-7, 1e-5, 1e-3, 0.05, 1.0])  # errors inside the deadband up to saturated currents
    period.ref_start = (rng.uniform(-1.0, 1.0, n)).tolist()
    period.dref = (scale * rng.standard_normal(n)).tolist()
    period.ff_a = (rng.standard_normal(n) * rng.choice([0.0, 1.0, 50.0])).tolist()
    period.integ = (rng.standard_normal(n) * 1e-3).tolist()
    budget = bank.i2t_budget
    period.i2t = (budget * rng.uniform(0.0, 1.2, n) * rng.choice([0.0, 1.0])).tolist()  # around fold and restore
    period.folded = (rng.uniform(size=n) < 0.5).tolist()
    period.limit_a = np.where(period.folded, bank.rated_a, bank.peak_a).tolist()
    return period


def test_the_drive_update_is_the_reference_bit_for_bit() -> None:
    bank = DriveBank(workpartner_description(), np.ones(5))
    rng = np.random.default_rng(20)
    n, folds = bank.nq, 0
    for case in range(CASES):
        a = random_drive(bank, rng)
        b = copy.copy(a)
        for name in (*DRIVE_ROWS, "folded"):
            setattr(b, name, list(getattr(a, name)))
        q = (np.array(a.ref_start) + rng.standard_normal(n) * rng.choice([1e-6, 1e-3, 0.1])).tolist()
        speed = bank.limit_speed * rng.choice([0.0, 0.5, 0.97, 1.1])  # the speed cap's band and beyond
        v = (speed * rng.choice([-1.0, 1.0], n) * rng.uniform(0.9, 1.0, n)).tolist()
        frac, dt = float(rng.choice([0.5, 1.0])), float(rng.choice([0.0005, 0.002]))
        before = list(a.folded)
        tau_a = a.update(q, v, frac, dt)
        tau_b = b.update_reference(q, v, frac, dt)
        folds += a.folded != before
        assert bits(tau_a) == bits(tau_b), f"case {case}: tau {tau_a} != {tau_b}"
        assert drive_state(a) == drive_state(b), f"case {case}: the drives' state differs"
        assert a._folds == b._folds, f"case {case}: the fold flag differs"
    assert folds > 10, f"the cases must fold back and restore some drives (did {folds})"


def random_joints(arm: RigidArm, rng: np.random.Generator) -> DynamicsPeriod:
    n = arm.nq
    q = rng.uniform(arm.q_min, arm.q_max)
    if rng.uniform() < 0.5:  # a joint beyond a hard stop
        j = int(rng.integers(n))
        q[j] = arm.q_max[j] + 0.01 if rng.uniform() < 0.5 else arm.q_min[j] - 0.01
    arm.q[:] = q
    arm.v[:] = rng.standard_normal(n) * rng.choice([0.0, 1e-4, 0.1, 1.0])
    arm.z[:] = rng.standard_normal(n) * 1e-5
    arm.stop_nm[:] = rng.standard_normal(n) * rng.choice([0.0, 1.0])
    arm.friction_nm[:] = 0.0
    return arm.begin()


@pytest.mark.parametrize("friction", [True, False])
def test_the_physics_step_is_the_reference_bit_for_bit(friction: bool) -> None:
    arm = RigidArm(workpartner_description(), friction=friction)
    rng = np.random.default_rng(21)
    beyond = 0
    for case in range(CASES):
        a = random_joints(arm, rng)
        saved = arm.state.copy()
        tau = (rng.standard_normal(arm.nq) * 20.0).tolist()
        dt, stops = float(rng.choice([0.0005, 0.001])), bool(rng.uniform() < 0.8)
        beyond += bool(np.any((arm.q < arm.q_min) | (arm.q > arm.q_max)))
        b = copy.copy(a)
        for name in JOINT_ROWS:
            setattr(b, name, list(getattr(a, name)))
        if case % 2:  # the relaxation rate carried from the last step, or computed afresh
            a._relax = b._relax = (np.abs(arm.v) * 3.0).tolist()
        b.step_reference(tau, dt, stops)
        after_b = arm.state.copy()
        arm.state[:] = saved
        a.step(tau, dt, stops)
        assert bits([getattr(a, n) for n in JOINT_ROWS]) == bits([getattr(b, n) for n in JOINT_ROWS]), f"case {case}"
        assert bits(a._relax) == bits(b._relax), f"case {case}: the relaxation rate differs"
        assert arm.state.tobytes() == after_b.tobytes(), f"case {case}: the arm's state array differs"
    assert beyond > 100, f"the cases must put joints beyond their hard stops (did {beyond})"


def test_the_kernel_refuses_what_it_cannot_take() -> None:
    import hardware.sim._kernel as _kernel

    bank = DriveBank(workpartner_description(), np.ones(5))
    p = bank.begin()
    with pytest.raises(ValueError, match="ref_start"):
        _kernel.drive_update(bank.loop_constants_packed, [0.0], p.dref, p.ff_a, p.integ, p.i2t, p.folded,
                             p.limit_a, [0.0] * 5, [0.0] * 5, 1.0, 0.001)  # fmt: skip
    with pytest.raises(ValueError, match="constants"):
        _kernel.drive_update(b"123", *([[0.0] * 5] * 5), p.folded, p.limit_a, [0.0] * 5, [0.0] * 5, 1.0, 0.001)


def test_a_period_in_one_kernel_call_is_the_python_sub_steps_bit_for_bit() -> None:
    """``ArmPhysics._integrate`` (``hardware.sim._kernel.period``) against ``_integrate_reference`` (the Python drive
    updates and physics steps) over periods with moving set-points, a timed push, a hand spring (contact forces
    that read the hand's motion) and a payload: the drives', the joints' and the readout's floats stay the same."""
    from hardware.sim.physics import ArmPhysics
    from hardware.world import ExternalForce, HandSpring, Payload, SimWorld, with_command

    desc = workpartner_description()
    rng = np.random.default_rng(24)
    q0 = np.array(desc.home_q_rad)
    arms = [ArmPhysics(desc, q0, friction=True, period_s=0.001, substeps=2) for _ in range(2)]
    ref = arms[1]
    ref._integrate = ref._integrate_reference  # type: ignore[method-assign]
    ref._follow = ref._follow_reference  # type: ignore[method-assign]  # the set-point and the stores in Python too
    world = SimWorld()
    push = ExternalForce((8.0, -3.0, 5.0), start_s=0.0505, duration_s=0.2)  # it starts mid-period
    for cmd in (Payload(2.0), push):
        world = with_command(world, cmd)
    for arm in arms:
        arm.set_world(world)
        arm.hold(keep_integrator=False)
    for k in range(600):
        t = k * 0.001
        if k == 300:  # a spring on the hand: the contact force reads the hand's position and velocity
            spring = with_command(world, HandSpring(target_m=(0.5, 0.1, 0.2), stiffness_n_per_m=300.0))
            for arm in arms:
                arm.set_world(spring)
        q_cmd = (q0 + 0.05 * np.sin(2.0 * np.pi * 2.0 * t) + rng.standard_normal(5) * 1e-4).tolist()
        for arm in arms:
            arm.period(q_cmd, t, arm.drives.max_speed)
            arm.outputs(t + 0.001, True)
        a, b = arms
        assert a.dyn.state.tobytes() == b.dyn.state.tobytes(), f"period {k}: the joints' state differs"
        assert a.drives.state.tobytes() == b.drives.state.tobytes(), f"period {k}: the drives' state differs"
        assert bits([a.mean_current_a, a.velocity_rad_s, *a._enc_at]) == bits(
            [b.mean_current_a, b.velocity_rad_s, *b._enc_at]
        ), f"period {k}: the readout differs"
    assert np.any(arms[0].dyn.v != 0.0) and np.abs(arms[0].dyn.q - q0).max() > 0.01, "the arm must move"


def test_the_readout_is_the_reference_bit_for_bit() -> None:
    """``Readout.sample``'s floats (``hardware.sim._kernel.readout``) against ``readout_reference`` on random states,
    with and without the wrist sensor, currents from rest to saturation (the per-mille quantisation, signed zeros)."""
    import hardware.sim._kernel as _kernel
    from hardware.sim.drive import CURRENT_NOISE_A
    from hardware.sim.readout import readout_reference

    rng = np.random.default_rng(25)
    lsb = (np.array([10.0, 8.0, 6.0, 3.0, 2.0]) * 1e-3).tolist()
    for case in range(500):
        q, dq = rng.uniform(-2, 2, 5).tolist(), rng.standard_normal(5).tolist()
        mean = (rng.standard_normal(5) * rng.choice([0.0, 1e-4, 1.0, 20.0])).tolist()
        noise = rng.standard_normal(11) * rng.choice([0.0, 1.0])
        ft_noise, ft_bias = [0.1] * 3 + [0.005] * 3, rng.uniform(-0.15, 0.15, 6).tolist()
        force = rng.standard_normal(3).tolist() if case % 2 else None
        args = (q, dq, mean, noise, lsb, CURRENT_NOISE_A, ft_noise, ft_bias, force)
        assert _kernel.readout(*args) == readout_reference(*args), f"case {case}"


@pytest.mark.parametrize("sensor", [True, False])
def test_a_following_period_and_its_outputs_in_one_kernel_call_are_the_python_bit_for_bit(sensor: bool) -> None:
    """``ArmPhysics._follow`` (``hardware.sim._kernel.follow``: the set-point, the sub-steps, the stores, the fault
    tests and the period end's outputs in one call) against ``_follow_reference`` + ``outputs`` in Python: set-points
    far enough for the speed and acceleration limits, a joint pushed into its hard stop, a push alone (in the kernel;
    it starts and ends mid-period), a payload, periods without contact, drives folding back at their I^2t budget,
    and a following-error fault. The drives', the joints' and the outputs' floats (encoder, force in end-effector
    axes, ground truth, the hand kept for the next period), and each period's fault, stay the same."""
    from hardware.sim.physics import ArmPhysics
    from hardware.world import ExternalForce, Payload, SimWorld, with_command

    desc = workpartner_description()
    rng = np.random.default_rng(26)
    q0 = np.array(desc.home_q_rad)
    q0[2] = desc.joints[2].q_max_rad - 0.004  # the elbow near its limit: the hard stops checked, and pushed into
    arms = [ArmPhysics(desc, q0, friction=True, period_s=0.001, substeps=2) for _ in range(2)]
    ref = arms[1]
    ref._integrate = ref._integrate_reference  # type: ignore[method-assign]
    ref._follow = ref._follow_reference  # type: ignore[method-assign]
    for arm in arms:
        arm.ft_sensor = sensor
        arm.hold(keep_integrator=False)
        arm.drives.i2t[:] = arm.drives.i2t_budget * 0.9995  # a saturated drive folds back within a few periods
    world = with_command(SimWorld(), Payload(1.5))
    push = ExternalForce((30.0, -10.0, 20.0), start_s=0.1005, duration_s=0.1502)  # starts and ends mid-period
    faults, folds, limited, stopped = [], 0, 0, 0
    for k in range(500):
        t = k * 0.001
        if k == 50:
            world = with_command(world, push)
            for arm in arms:
                arm.set_world(world)
        if k < 40:  # a far set-point: the speed limit, then the acceleration ramp
            q_cmd = (q0 + np.array([0.6, -0.5, 0.4, 0.8, -0.7]) * min(1.0, k / 10)).tolist()
        else:
            q_cmd = (q0 + 0.05 * np.sin(2.0 * np.pi * 3.0 * t) + rng.standard_normal(5) * 1e-4).tolist()
        if k == 480:  # the joints knocked 0.2 rad off their references: a following-error fault
            for arm in arms:
                arm.dyn.q[:] += 0.2
                arm._dyn_period = None
        got = [arm.period(q_cmd, t, arm.drives.max_speed) for arm in arms]
        outs = [arm.outputs(t + 0.001, sensor) for arm in arms]
        a, b = arms
        assert got[0] == got[1], f"period {k}: the fault differs: {got}"
        faults += [got[0][1]] if got[0][1] else []
        assert a.dyn.state.tobytes() == b.dyn.state.tobytes(), f"period {k}: the joints' state differs"
        assert a.drives.state.tobytes() == b.drives.state.tobytes(), f"period {k}: the drives' state differs"
        assert a.drives.folded.tobytes() == b.drives.folded.tobytes(), f"period {k}: the fold-back differs"
        assert bits([a.mean_current_a, a.velocity_rad_s, *a._enc_at]) == bits(
            [b.mean_current_a, b.velocity_rad_s, *b._enc_at]
        ), f"period {k}: the readout differs"
        assert bits(list(outs[0][:2]) + [list(x) for x in outs[0][2]]) == bits(
            list(outs[1][:2]) + [list(x) for x in outs[1][2]]
        ), f"period {k}: the outputs differ: {outs}"
        assert bits(a._hand_at[:2]) == bits(b._hand_at[:2]), f"period {k}: the hand kept differs"
        assert a._hand_at[2].tobytes() == b._hand_at[2].tobytes(), f"period {k}: the hand's Jacobian kept differs"
        folds += int(a.drives.folded.sum())
        stopped += bool(np.any(a.dyn.stop_nm))
        limited += int(np.any(np.abs(a.drives.v_ff) >= a.drives.max_speed * 0.999))
        if got[0][1]:
            for arm in arms:
                arm.brake()
                arm.hold(keep_integrator=False)
    assert folds > 0, "some drive must fold back"
    assert limited > 0, "some period must run at the speed limit"
    assert stopped > 0, "some period must end with a joint in its hard stop"
    assert "following_error" in faults, f"the far set-point must fault (faults: {faults})"


@pytest.mark.parametrize("rt_in_c", [True, False])
@pytest.mark.parametrize("ft_sensor", [True, False])
def test_the_simulated_arm_reads_the_same_with_its_periods_in_python(
    ft_sensor: bool, rt_in_c: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two ``SimArm``s, one with its physics' periods in C (the default: the period samples its sensors in the kernel,
    ``Readout.kernel_args``) and one with them in Python (``_follow_reference``, ``_integrate_reference``: the sensors
    sampled by ``Readout.sample``), through enable, set-points, a payload, pushes (in the kernel), a hand spring (the
    Python contact), a quick stop, a reset and a re-enable: every ``read()`` (its arrays, time and flags) and the
    ground truth are the same, bit for bit (the noise drawn once per sample, in the same order). The hand force's R^T f
    in the kernel (``rt_in_c``: only where ``rt_times_matches_numpy`` holds, as on this machine) or through numpy's
    matmul."""
    import hardware.sim.physics as physics
    from hardware.sim import SimArm

    if rt_in_c and not physics.RT_IN_C:
        pytest.skip("the kernel's R^T f differs from numpy's matmul on this machine: the period uses numpy's")
    monkeypatch.setattr(physics, "RT_IN_C", rt_in_c)
    from hardware.world import ExternalForce, HandSpring, Payload, WorldCommand

    desc = workpartner_description()
    arms = [SimArm(desc, seed=7, ft_sensor=ft_sensor) for _ in range(2)]
    ref = arms[1]._physics
    ref._follow = ref._follow_reference  # type: ignore[method-assign]
    ref._integrate = ref._integrate_reference  # type: ignore[method-assign]
    q0 = np.array(desc.home_q_rad)
    push = ExternalForce((12.0, -5.0, 8.0), start_s=0.1205, duration_s=0.15)
    spring = HandSpring(target_m=(0.55, 0.1, 0.25), stiffness_n_per_m=150.0)
    script: dict[int, WorldCommand] = {10: Payload(2.5), 100: push, 300: spring, 400: HandSpring()}
    sampled = 0
    for arm in arms:
        arm.enable()
    for k in range(600):
        for arm in arms:
            if k in script:
                arm.set_world(script[k])
            if k == 450:
                arm.stop()
            elif k == 520:
                arm.reset()
                arm.enable()
            arm.command(q0 + 0.04 * np.sin(2.0 * np.pi * 2.0 * k * 0.001))
        sampled += arms[0]._physics.sampled is not None
        a, b = (arm.read() for arm in arms)
        assert (a.t_s, a.enabled, a.stopped, a.faults) == (b.t_s, b.enabled, b.stopped, b.faults), f"tick {k}"
        for name in ("q_rad", "dq_rad_s", "current_a"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), f"tick {k}: {name} differs"
        assert (a.wrench is None) == (b.wrench is None) == (not ft_sensor)
        assert a.wrench is None or a.wrench.tobytes() == b.wrench.tobytes(), f"tick {k}: the wrench differs"  # type: ignore[union-attr]
        assert arms[0].applied_force_n().tobytes() == arms[1].applied_force_n().tobytes(), f"tick {k}: applied"
        assert arms[0].hand_position_m().tobytes() == arms[1].hand_position_m().tobytes(), f"tick {k}: hand"
    assert sampled > 300, f"most ticks must sample in the kernel (did {sampled})"


def test_the_kernels_hand_force_is_used_only_where_it_is_numpys_bit_for_bit() -> None:
    """``rt_times_matches_numpy`` accepts the kernel's R^T f exactly when it is numpy's matmul on its cases: a sum in
    another order (numpy's own loop, no fused multiply-add) or zeros of the other sign are refused."""
    import hardware.sim._kernel as _kernel
    from hardware.sim.scalar import rt_times_matches_numpy

    def plain(rt: np.ndarray, f: np.ndarray) -> list[float]:
        return [rt[i, 0] * f[0] + rt[i, 1] * f[1] + rt[i, 2] * f[2] for i in range(3)]

    def signed(rt: np.ndarray, f: np.ndarray) -> list[float]:
        return [-0.0 if x == 0.0 else x for x in (rt @ f).tolist()]  # numpy's, but its zeros negative

    def numpys(rt: np.ndarray, f: np.ndarray) -> list[float]:
        return (rt @ f).tolist()

    assert not rt_times_matches_numpy(plain)
    assert not rt_times_matches_numpy(signed)
    assert rt_times_matches_numpy(numpys)
    rng = np.random.default_rng(27)
    agree = True
    for _ in range(200):
        rt = np.asfortranarray(rng.standard_normal((3, 3))).T
        f = rng.standard_normal(3) * 30.0
        agree &= bits(_kernel.rt_times(rt, f)) == bits((rt @ f).tolist())
    if agree:  # the kernel's is numpy's here: the check must say so (where it is not, the period uses numpy's)
        assert rt_times_matches_numpy()
