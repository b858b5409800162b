"""The simulated arm's compiled rigid-body calls (hardware/sim/_aba.h through ``hardware.sim.rigid_calls``) against
pinocchio's: ABA with the armature and the payload, the hand's pose and Jacobian; the fallback to pinocchio when the
chain disagrees; bad arguments refused (issue 20: the simulator's physics without a boost.python call per sub-step)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hardware.chain
import hardware.sim._kernel as _kernel
from hardware.description import simpartner_description, workpartner_description
from hardware.sim import SimArm
from hardware.sim.dynamics import RigidArm


def _states(arm: RigidArm, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    n = arm.nq
    return [
        (rng.uniform(-np.pi, np.pi, n), 3.0 * rng.standard_normal(n), 40.0 * rng.standard_normal(n))
        for _ in range(count)
    ]


@pytest.mark.parametrize("make", [workpartner_description, simpartner_description])
@pytest.mark.parametrize("payload_kg", [0.0, 3.11])
def test_the_compiled_aba_and_hand_equal_pinocchios(make: object, payload_kg: float) -> None:
    arm = RigidArm(make())  # type: ignore[operator]
    arm.set_payload(payload_kg)  # the chain is packed anew with the payload's inertia (a stale one is off by ~10 %)
    assert arm.aba_call[0] is _kernel.aba and arm.jacobian_call[0] is _kernel.hand
    aba, *args = arm.aba_call
    worst_acc = worst_kin = 0.0
    for q, v, tau in _states(arm, 200, 1):
        arm.q[:], arm.v[:], arm.tau_buffer[:] = q, v, tau
        ours = aba(*args).copy()
        ref = pin.aba(arm.model, arm.data, q, v, tau)
        worst_acc = max(worst_acc, float(np.abs(ours - ref).max() / max(1.0, np.abs(ref).max())))
        p, J = arm.hand()
        p, J, R = p.copy(), J.copy(), arm.ee_rotation().copy()
        J_pin = pin.computeFrameJacobian(arm.model, arm.data, q, arm.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        pose = arm.data.oMf[arm.ee_frame_id]
        assert np.array_equal(arm.hand_position(), p)  # forward kinematics alone: the same pose
        worst_kin = max(worst_kin, float(max(np.abs(J - J_pin).max(), np.abs(p - pose.translation).max())))
        worst_kin = max(worst_kin, float(np.abs(R - pose.rotation).max()))
    assert worst_acc < 1e-13, worst_acc  # rounding: ~3e-16 relative
    assert worst_kin < 1e-14, worst_kin


def test_a_chain_that_disagrees_with_pinocchio_leaves_the_simulator_on_pinocchio(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(hardware.chain, "_axis", lambda joint: (1.0, 0.0, 0.0))  # every joint packed about x
    arm = RigidArm(workpartner_description())
    assert arm.aba_call[0] is pin.aba and arm.jacobian_call[0] is pin.computeFrameJacobian
    sim = SimArm(workpartner_description())  # and the simulated arm runs on it
    sim.enable()
    q0 = sim.read().q_rad.copy()
    for _ in range(50):
        sim.command(q0 + 0.01)
    assert np.all(np.isfinite(sim.read().q_rad))


def test_the_compiled_calls_refuse_bad_arguments() -> None:
    arm = RigidArm(workpartner_description())
    aba, chain, out, q, v, tau = arm.aba_call
    with pytest.raises(ValueError, match="chain must be"):
        aba(np.zeros(7), out, q, v, tau)
    with pytest.raises(ValueError, match="tau must be"):
        aba(chain, out, q, v, np.zeros(4))
    with pytest.raises(ValueError, match="C-contiguous"):
        aba(chain, np.zeros(5)[::2], q, v, tau)
    with pytest.raises(TypeError, match="5 arguments"):
        aba(chain, out, q, v)
    _, chain, q, p, RT, like = arm.jacobian_call
    with pytest.raises(ValueError, match=r"\(6, n\)"):
        _kernel.hand(chain, q, p, RT, np.zeros((6, 6)))
    with pytest.raises(ValueError, match="RT_out"):
        _kernel.hand(chain, q, p, np.zeros(8), like)
    massless = np.array(chain)
    last = 1 + 4 * 28 + 15  # the last body's mass, centre and inertia (hardware/chain.h's layout) ...
    massless[last : last + 13] = 0.0
    massless[-1] = 0.0  # ... and its armature: nothing to accelerate about joint 5
    with pytest.raises(ValueError, match="joint 5 has no inertia"):
        aba(massless, out, q, v, tau)
