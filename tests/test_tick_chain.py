"""The compiled serial-chain kinematics (controller/_chain.c, controller/chain.py) against pinocchio (issue 20).

The controller's per-tick FK + Jacobian, its DLS iteration and the damped force solve run in C for an arm that is a
serial chain of revolute joints; ``chain_params`` packs the chain and checks it against pinocchio before it is used.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import controller._chain as _chain
import controller.chain as chain
import hardware.chain
from controller.current_force import CurrentForce
from controller.kinematics import ArmModel, simpartner_arm, workpartner_arm
from hardware.description import Tool

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def arms() -> list[tuple[str, ArmModel]]:
    tool = Tool(offset_m=(0.02, -0.01, 0.12), mass_kg=0.5, com_m=(0.0, 0.0, 0.05))
    return [("workpartner", workpartner_arm()), ("tool", workpartner_arm(tool)), ("simpartner", simpartner_arm())]


@pytest.mark.parametrize("name, arm", arms())
def test_position_jacobian_and_orientation_are_pinocchios(name: str, arm: ArmModel) -> None:
    assert arm.chain is not None, f"{name} must run the compiled chain"
    rng = np.random.default_rng(5)
    data = arm.model.createData()
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(np.maximum(arm.q_min_rad, -4.0), np.minimum(arm.q_max_rad, 4.0))
        p, J = arm.position_and_jacobian(q)
        J_pin = pin.computeFrameJacobian(arm.model, data, q, arm.ee_frame_id, LWA)
        pin.updateFramePlacement(arm.model, data, arm.ee_frame_id)
        oMf = data.oMf[arm.ee_frame_id]
        worst = max(worst, *(float(np.abs(a - b).max()) for a, b in ((p, oMf.translation), (J, J_pin))))
        worst = max(worst, float(np.abs(arm.ee_rotation - oMf.rotation).max()))
    assert worst <= 1e-13, f"{name}: off pinocchio by {worst:.3g}"


def test_each_call_returns_new_arrays() -> None:
    """A Step holds the arrays it is given: the next tick's kinematics must not change them."""
    arm = workpartner_arm()
    p1, J1 = arm.position_and_jacobian(arm.home_q_rad)
    keep = p1.copy(), J1.copy()
    p2, J2 = arm.position_and_jacobian(arm.home_q_rad + 0.3)
    assert p2 is not p1 and J2 is not J1
    np.testing.assert_array_equal(p1, keep[0])
    np.testing.assert_array_equal(J1, keep[1])


def test_a_model_that_is_no_revolute_chain_keeps_pinocchio() -> None:
    """A floating base (pinocchio's sample humanoid) is no chain: None, and ``ArmModel`` would call pinocchio."""
    humanoid = pin.buildSampleModelHumanoid()
    assert chain.chain_params(humanoid, humanoid.nframes - 1) is None


def test_a_chain_that_disagrees_with_pinocchio_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check, not the packing, decides: a chain packed with a wrong joint axis is refused."""
    arm = workpartner_arm()
    assert chain.chain_params(arm.model, arm.ee_frame_id) is not None
    monkeypatch.setattr(hardware.chain, "_axis", lambda joint: (1.0, 0.0, 0.0))
    assert chain.chain_params(arm.model, arm.ee_frame_id) is None


def test_the_compiled_calls_refuse_bad_arguments_with_an_error() -> None:
    arm = workpartner_arm()
    assert arm.chain is not None
    p, J, R = np.empty(3), np.empty((6, 5)), np.empty((3, 3))
    with pytest.raises(ValueError, match="q must be 5 floats"):
        _chain.fk(arm.chain, [0.0] * 4, p, J, R)
    with pytest.raises(ValueError, match="J_out"):
        _chain.fk(arm.chain, [0.0] * 5, p, np.empty((6, 4)), R)
    with pytest.raises(ValueError, match="chain must be"):
        _chain.fk(np.zeros(7), [0.0] * 5, p, J, R)
    with pytest.raises(ValueError, match="read-only"):
        _chain.fk(arm.chain, [0.0] * 5, arm.chain[:3], J, R)  # the chain itself is read-only
    with pytest.raises(ValueError, match="settings"):
        _chain.dls3(arm.chain, [0.5, 0.0, 0.0], [0.0] * 5, [-1.0] * 5, [1.0] * 5, (1e-6,), None, None)
    with pytest.raises(ValueError, match="J must be"):
        _chain.damped_force3(np.zeros((3, 5)), [0.0] * 5, 0.0)


def test_the_damped_force_is_numpys_and_a_singular_system_falls_back() -> None:
    arm = workpartner_arm()
    est = CurrentForce(arm)
    rng = np.random.default_rng(9)
    for _ in range(200):
        _, J = arm.position_and_jacobian(rng.uniform(arm.q_min_rad, arm.q_max_rad))
        tau = rng.standard_normal(5)
        Jv = J[:3]
        want = np.linalg.solve(Jv @ Jv.T + est.lam2 * np.eye(3), Jv @ tau)
        got = _chain.damped_force3(J, tau.tolist(), est.lam2)
        assert got is not None
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-12)
        # a second right-hand side (the friction band's): the same solve, its length in the fourth item, bit for bit
        band = rng.uniform(0.0, 2.0, 5).tolist()
        both = _chain.damped_force3(J, tau.tolist(), est.lam2, band)
        alone = _chain.damped_force3(J, band, est.lam2)
        assert both is not None and alone is not None and both[:3] == got
        assert both[3] == math.sqrt(alone[0] * alone[0] + alone[1] * alone[1] + alone[2] * alone[2])
    assert _chain.damped_force3(np.zeros((6, 5)), [1.0] * 5, 0.0) is None  # J = 0, no damping: singular
    assert _chain.damped_force3(np.zeros((6, 5)), [1.0] * 5, 0.0, [1.0] * 5) is None


def test_the_blind_force_is_the_same_solved_beside_the_residual_or_alone() -> None:
    """CurrentForce.update solves the friction band's force with the residual's (one compiled call) and
    blind_force_n hands it out for that J; for another J it solves again: both give the same number."""
    arm = workpartner_arm()
    est = CurrentForce(arm)
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(arm.q_min_rad, arm.q_max_rad)
        _, J = arm.position_and_jacobian(q)
        est.update(q, rng.normal(0.0, 0.2, 5), rng.normal(0.0, 2.0, 5), J, 0.001)
        cached = est.blind_force_n(J)
        assert cached == est.blind_force_n(J.copy())  # another array, the same values: solved anew
        x = np.linalg.solve(J[:3] @ J[:3].T + est.lam2 * np.eye(3), J[:3] @ est.blind_band_nm)
        assert cached == pytest.approx(float(np.linalg.norm(x)), rel=1e-12)
        other = arm.position_and_jacobian(q + 0.1)[1]  # not the update's J: not its answer
        y = np.linalg.solve(other[:3] @ other[:3].T + est.lam2 * np.eye(3), other[:3] @ est.blind_band_nm)
        assert est.blind_force_n(other) == pytest.approx(float(np.linalg.norm(y)), rel=1e-12)


@pytest.mark.parametrize("name, arm", arms())
def test_the_observers_dynamics_terms_are_pinocchios(name: str, arm: ArmModel) -> None:
    """g(q), M(q) dq + g(q) and C(q, dq)^T dq (the momentum observer's terms) at random states, fast and slow."""
    assert arm.chain is not None
    rng = np.random.default_rng(6)
    data = arm.model.createData()
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(np.maximum(arm.q_min_rad, -4.0), np.minimum(arm.q_max_rad, 4.0))
        dq = rng.standard_normal(arm.nq) * rng.choice([1e-3, 1.0, 3.0])
        got = _chain.observer_terms(arm.chain, q, dq)
        want = (
            pin.computeGeneralizedGravity(arm.model, data, q),
            pin.rnea(arm.model, data, q, np.zeros(arm.nq), dq),
            pin.computeCoriolisMatrix(arm.model, data, q, dq).T @ dq,
        )
        worst = max(worst, *(float(np.abs(np.array(a) - b).max()) for a, b in zip(got, want, strict=True)))
    assert worst <= 1e-12, f"{name}: off pinocchio by {worst:.3g} N m"


def test_a_chain_with_wrong_inertias_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check covers the dynamics too: a chain packed with the upper arm's mass doubled is refused."""
    arm = workpartner_arm()
    packed = chain.pack_chain

    def heavier(model: pin.Model, ee_frame_id: int) -> np.ndarray | None:
        params = packed(model, ee_frame_id)
        assert params is not None
        params = params.copy()
        params[1 + 2 * 28 + 15] *= 2.0  # joint 2's body's mass (28 values a joint; the mass after R, t and axis)
        return params

    monkeypatch.setattr(chain, "pack_chain", heavier)
    assert chain.chain_params(arm.model, arm.ee_frame_id) is None


def test_the_controllers_step_has_every_field_of_a_step() -> None:
    """``step_of`` skips the dataclass's __init__: the controller must still give a Step every field, with its type."""
    from dataclasses import fields

    from controller import Controller
    from controller.types import STEP_FIELDS, Step
    from hardware.ideal import IdealArm

    arm = workpartner_arm()
    ideal, ctl = IdealArm(arm.description), Controller(arm)
    step = ctl.step(ideal.read(), None, 0.001)
    assert isinstance(step, Step) and tuple(vars(step)) == STEP_FIELDS == tuple(f.name for f in fields(Step))
    with pytest.raises(AttributeError):
        step.payload_kg = 1.0  # type: ignore[misc]  # still frozen
