"""The controller's C kernels (controller/_kernel.c, controller/_chain.c) against the Python they compile (issue 20).

``CurrentForce.update`` runs ``controller._kernel.observer_joints``; ``controller.observer.observer_joints`` is the
same law written in Python. Both run from the same state on the same inputs: random joint states across the
observer's regimes (its start, joints at rest and sliding, turning against their last motion, inside and outside
the dead zone, a payload or none), and every float they leave (returned or in the state lists) must be the same
double (``struct`` bytes, so -0.0 and NaN count).
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

import controller._kernel as _kernel
from controller.observer import observer_joints

CASES = 2000
#: Largest difference between the compiled DLS and the Python reference [rad, m] (rounding: ~1e-15).
DLS_AGREEMENT = 1e-12
#: A stall (out of reach) may be declared this many steps apart, and its residual differ by this [m] (1 of 300
#: cases: 23 and 25 steps, 6e-9 m).
STALL_STEPS, STALL_RESIDUAL_M = 3, 1e-6
N = 5


def bits(values: list[float]) -> bytes:
    return struct.pack(f"@{len(values)}d", *values)


def test_the_observer_joints_are_the_reference_bit_for_bit() -> None:
    rng = np.random.default_rng(22)
    seen = {"detectable": 0, "hidden": 0, "moved": 0, "payload": 0}
    for case in range(CASES):
        small = rng.choice([0.0, 1e-4, 1e-2, 1.0], N)  # at rest to sliding, per joint
        q, dq = rng.uniform(-1.0, 1.0, N).tolist(), (small * rng.standard_normal(N)).tolist()
        inputs = [q, dq] + [rng.standard_normal(N).tolist() for _ in range(8)]  # cur, k, g, p, ct, Jx, Jy, Jz
        w = tuple(rng.standard_normal(3).tolist()) if rng.uniform() < 0.3 else None
        params = [rng.uniform(0.0, 2.0, N).tolist() for _ in range(5)] + [rng.uniform(0.0, 1e-3, N).tolist()]
        state = [
            rng.choice([-1.0, 0.0, 1.0], N).tolist(),  # d
            (np.array(q) + rng.uniform(-2e-3, 2e-3, N)).tolist(),  # anchor: inside and outside the play
            *[(rng.standard_normal(N) * rng.choice([0.01, 1.0])).tolist() for _ in range(6)],
        ]
        scalars = [float(rng.uniform(0.01, 0.2)), 1.0 / 0.01, float(rng.uniform(1.0, 150.0)), 0.001, 0.01]
        started = bool(rng.uniform() < 0.8)
        if rng.uniform() < 0.25:  # every joint at rest where it stopped, inside a wide dead zone: not detectable
            dq[:] = [0.0] * N
            state[1], state[2], state[7] = list(q), [1e6] * N, [0.0] * N  # anchor, blind, v_f
        mine = [list(s) for s in state]
        ref = [list(s) for s in state]
        got = _kernel.observer_joints(*inputs, w, *params, *mine, *scalars, started)
        want = observer_joints(*inputs, w, *params, *ref, *scalars, started)  # type: ignore[arg-type]
        assert got is want, f"case {case}: detectable {got} != {want}"
        for k, (a, b) in enumerate(zip(mine, ref, strict=True)):
            assert bits(a) == bits(b), f"case {case}: state list {k} differs: {a} != {b}"
        seen["detectable" if want else "hidden"] += 1
        seen["moved"] += ref[0] != state[0]
        seen["payload"] += w is not None
    assert min(seen.values()) > 100, f"the cases must cover every regime: {seen}"


def test_the_dls_iteration_is_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """``solve_prepared`` (compiled for the 3-row task: ``controller._chain.dls3``) against ``_solve_from`` (the
    Python iteration on numpy's SVD) on targets near and far (converged in a few steps, capped steps, joints locked
    at a limit, stalled out of reach, out of iterations), from the controller's start kinematics or none: the same
    outcome, iterations and reason, q and position equal to rounding (``DLS_AGREEMENT``: the two SVDs differ in
    their last bits, and a locked joint's re-solve or a stall amplifies that a little)."""
    import controller.dls as dls
    from controller.dls import _solve_from, dls_settings, solve_prepared
    from controller.kinematics import workpartner_arm
    from controller.safety import ik_limits

    arm = workpartner_arm()
    assert arm.chain is not None, "the WorkPartner arm must run the compiled chain"
    rng = np.random.default_rng(23)
    lo0, hi0 = arm.q_min_rad.tolist(), arm.q_max_rad.tolist()
    seen: dict[str, int] = {}
    locked = [0]  # the reference's locked re-solves (a joint crossing a limit)
    python_update = dls._limited_update

    def counted_update(q: list[float], dq: list[float], *args: object) -> list[float]:
        locked[0] += any(not a <= v + d <= b for v, d, a, b in zip(q, dq, args[-2], args[-1], strict=True))  # type: ignore[call-overload]
        return python_update(q, dq, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(dls, "_limited_update", counted_update)
    for case in range(300):
        q0 = rng.uniform(arm.q_min_rad, arm.q_max_rad)
        if case % 3 == 0:  # a joint at its limit: the step crosses it and is locked there
            j = int(rng.integers(arm.nq))
            q0[j] = arm.q_max_rad[j] - 0.011 if rng.uniform() < 0.5 else arm.q_min_rad[j] + 0.011
        q0.setflags(write=False)
        p0 = arm.position(q0)
        target = (p0 + rng.standard_normal(3) * rng.choice([1e-4, 1e-2, 0.2, 2.0])).tolist()
        cfg = dls_settings(tol_m=1e-6, max_iterations=int(rng.choice([3, 30])))
        lo, hi = ik_limits(q0.tolist(), lo0, hi0, 0.01)
        start = arm.position_and_jacobian(q0) if case % 2 else None
        got = solve_prepared(arm, target, q0, cfg, lo, hi, start)
        want = _solve_from(arm, target, q0, cfg, lo, hi, start, None)
        assert got.reason.split(" (")[0] == want.reason.split(" (")[0], case
        off = max(float(np.abs(got.q - want.q).max()), float(np.abs(got.position_m - want.position_m).max()))
        kind = want.reason.split(" ")[0].rstrip(":")
        if kind == "stalled":  # declared after 5 steps of < 1e-9 relative progress: rounding may move it a step or two
            assert abs(got.iterations - want.iterations) <= STALL_STEPS, case
            assert abs(got.residual_m - want.residual_m) <= STALL_RESIDUAL_M, f"case {case}: residual"
        else:
            assert got.iterations == want.iterations, case
            assert off <= DLS_AGREEMENT, f"case {case}: q {got.q} != {want.q} (off by {off:.3g})"
            assert abs(got.residual_m - want.residual_m) <= DLS_AGREEMENT, f"case {case}: residual"
        seen[kind] = seen.get(kind, 0) + 1
    assert set(seen) == {"converged", "max_iterations", "stalled"} and min(seen.values()) >= 10, seen
    assert locked[0] >= 20, f"the cases must lock joints at a limit (did {locked[0]})"


def test_the_compiled_reach_is_the_python_one() -> None:
    """``Reach.joints`` in one compiled call (IK bounds, DLS, joint speed limit: ``controller._chain.reach3``) against
    its Python path (``safety.ik_limits``, ``solve_prepared``, ``safety.limit_joint_step``) on set-points near and
    far from the previous command, some beyond the joints' speed: the same refusals and scales, q to rounding."""
    from controller.config import ControllerConfig
    from controller.kinematics import workpartner_arm
    from controller.reach import Reach

    arm = workpartner_arm()
    compiled, python = Reach(arm, ControllerConfig()), Reach(arm, ControllerConfig())
    python._compiled = False
    assert compiled._compiled, "the WorkPartner arm must reach through the compiled chain"
    rng = np.random.default_rng(24)
    seen = {"ok": 0, "scaled": 0, "refused": 0}
    for case in range(400):
        q_cmd = rng.uniform(arm.q_min_rad + 0.02, arm.q_max_rad - 0.02)
        q_cmd.setflags(write=False)
        target = (arm.position(q_cmd) + rng.standard_normal(3) * rng.choice([1e-5, 1e-3, 0.05])).tolist()
        start = arm.position_and_jacobian(q_cmd) if case % 2 else None
        got = compiled.joints(target, q_cmd, start, 0.001)
        want = python.joints(target, q_cmd, start, 0.001)
        if want[0] is None:
            assert got[0] is None and got[1:] == want[1:], f"case {case}: {got[2]!r} != {want[2]!r}"
            seen["refused"] += 1
            continue
        assert got[0] is not None, f"case {case}: refused {got[2]!r}"
        assert not got[0].flags.writeable
        np.testing.assert_allclose(got[0], want[0], rtol=0.0, atol=DLS_AGREEMENT, err_msg=f"case {case}")
        assert abs(got[1] - want[1]) <= 1e-9 and (got[1] == 1.0) == (want[1] == 1.0), f"case {case}: scale"
        if want[1] < 1.0:
            assert got[3] is not None and want[3] is not None
            np.testing.assert_allclose(got[3], want[3], rtol=0.0, atol=DLS_AGREEMENT, err_msg=f"case {case}")
        else:
            assert got[3] is None and want[3] is None
        seen["ok" if want[1] == 1.0 else "scaled"] += 1
    assert min(seen.values()) >= 20, seen


@pytest.mark.parametrize("variant", ["plain", "payload, offsets and a k per sign"])
def test_the_current_force_in_one_call_is_the_step_by_step_update_bit_for_bit(variant: str) -> None:
    """``CurrentForce.update`` (one ``controller._chain.current_force`` call) against ``CurrentForce._update`` (the
    observer's terms, joints, damped force and low-pass, one call each): two estimators fed the same states."""
    from controller.current_force import CurrentForce
    from controller.kinematics import workpartner_arm

    arm = workpartner_arm()
    extra = variant != "plain"
    desc_k = np.array([j.torque_per_amp_nm for j in arm.description.joints])
    kwargs = {"torque_per_amp_neg_nm": desc_k * 1.1} if extra else {}
    one, steps = CurrentForce(arm, **kwargs), CurrentForce(arm, **kwargs)  # type: ignore[arg-type]
    if extra:
        for est in (one, steps):
            est.set_payload(1.7)
            est._offset_a[:] = [0.01, -0.02, 0.0, 0.03, -0.01]  # a current offset per drive (JointSpec's)
            est._offset = True
        one._lists = (*one._lists[:2], one._offset_a, *one._lists[3:])
    rng = np.random.default_rng(3)
    q = arm.home_q_rad.copy()
    for k in range(CASES):
        if k % 500 == 250:
            one.tare(), steps.tare()  # a restart of the observer
        q = q + rng.normal(0.0, 2e-3, N) * (k % 7 != 0)  # some ticks at rest
        dq = rng.normal(0.0, 0.2, N) * (k % 5 != 0)
        cur = rng.normal(0.0, 2.0, N)
        cur[k % N] = -0.0 if k % 3 else 0.0
        _, J = arm.position_and_jacobian(q)
        dt = 0.001 if k < CASES // 2 else 0.004  # a new period restarts both
        a = one.update(q, dq, cur, J, dt)
        b = steps._update(q, dq, cur, J, dt)
        assert a.tobytes() == b.tobytes(), f"case {k}: the force differs"
        assert one.detectable == steps.detectable, f"case {k}"
        assert bits(one._tau) == bits(steps._tau) and bits(one._blind) == bits(steps._blind), f"case {k}"
        assert bits(one._integral) == bits(steps._integral) and bits(one._v_f) == bits(steps._v_f), f"case {k}"
        assert one.blind_force_n(J) == steps.blind_force_n(J), f"case {k}: the band's force differs"


def test_the_sensor_force_in_one_call_is_the_python_law_bit_for_bit() -> None:
    """``SensorForce.update`` (``controller._chain.sensor_force``) against ``update_reference`` past the tare: random
    orientations and wrenches, a payload change, a new period; every estimate the same double."""
    from controller.force import SensorForce
    from controller.kinematics import workpartner_arm

    arm = workpartner_arm()
    one, ref = SensorForce(arm, tare_samples=5), SensorForce(arm, tare_samples=5)
    rng = np.random.default_rng(4)
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    for _ in range(5):  # the same tare for both
        w = rng.normal(0.0, 1.0, 6)
        one.update(R, w, 0.001), ref.update(R, w, 0.001)
    for k in range(CASES):
        if k == CASES // 3:
            one.set_payload(2.5), ref.set_payload(2.5)
        R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        w = rng.normal(0.0, 20.0, 6) * 10.0 ** rng.uniform(-3, 1)
        w[k % 3] = -0.0 if k % 2 else 0.0
        dt = 0.001 if k < CASES // 2 else 0.004
        a, b = one.update(R, w, dt), ref.update_reference(R, w, dt)
        assert a.tobytes() == b.tobytes(), f"case {k}"
        assert not a.flags.writeable
