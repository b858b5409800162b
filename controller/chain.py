"""An arm's pinocchio model as a serial chain of revolute joints for the compiled kinematics (``controller._chain``).

``chain_params(model, ee_frame_id)`` packs the chain (``controller/_chain.c`` module doc gives the layout) when the
model is one: every joint revolute about a fixed axis (pinocchio's RX, RY, RZ or RevoluteUnaligned), each the child of
the one before, the end-effector frame on the last. It then checks the compiled kinematics against pinocchio's at
seeded poses across the joint range: position, Jacobian and orientation, and the momentum observer's dynamics terms
(``observer_terms``: g(q), M(q) dq + g(q), C(q, dq)^T dq at seeded velocities) within ``AGREEMENT`` (they agree to
rounding, ~1e-15); a model that is not such a chain, or disagrees, gets None and ``ArmModel`` keeps pinocchio's calls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import controller._chain as _chain

#: Largest difference from pinocchio accepted at the check [m, m/rad, 1, N m] (rounding is ~1e-15).
AGREEMENT = 1e-11
#: Poses of the check (seeded, uniform within the joint limits clipped to +-pi).
CHECK_POSES = 8
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _axis(joint: pin.JointModel) -> tuple[float, float, float] | None:
    name = joint.shortname()
    if name in _AXES:
        return _AXES[name]
    if name == "JointModelRevoluteUnaligned":
        a = np.asarray(joint.extract().axis, dtype=float)
        return (float(a[0]), float(a[1]), float(a[2]))
    return None


def _packed(model: pin.Model, ee_frame_id: int) -> np.ndarray | None:
    n = model.njoints - 1
    if n < 1 or model.nq != n or model.frames[ee_frame_id].parentJoint != n:
        return None
    values: list[float] = [float(n)]
    for i in range(1, n + 1):
        axis = _axis(model.joints[i])
        if axis is None or model.parents[i] != i - 1:
            return None
        M, inertia = model.jointPlacements[i], model.inertias[i]
        values += [*M.rotation.ravel().tolist(), *M.translation.tolist(), *axis]
        values += [float(inertia.mass), *inertia.lever.tolist(), *inertia.inertia.ravel().tolist()]
    F = model.frames[ee_frame_id].placement
    values += [*F.rotation.ravel().tolist(), *F.translation.tolist(), *model.gravity.linear.tolist()]
    params = np.array(values)
    params.setflags(write=False)
    return params


def chain_params(model: pin.Model, ee_frame_id: int) -> np.ndarray | None:
    """The chain of ``model`` to the end-effector frame for ``controller._chain``, checked; None when it is none."""
    params = _packed(model, ee_frame_id)
    if params is None:
        return None
    data = model.createData()
    rng = np.random.default_rng(0)
    lo = np.maximum(model.lowerPositionLimit, -np.pi)
    hi = np.minimum(model.upperPositionLimit, np.pi)
    n = model.nq
    p, J, R = np.empty(3), np.empty((6, n)), np.empty((3, 3))
    for _ in range(CHECK_POSES):
        q = rng.uniform(lo, hi)
        _chain.fk(params, q, p, J, R)
        J_pin = pin.computeFrameJacobian(model, data, q, ee_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(model, data, ee_frame_id)
        oMf = data.oMf[ee_frame_id]
        off = max(np.abs(p - oMf.translation).max(), np.abs(J - J_pin).max(), np.abs(R - oMf.rotation).max())
        dq = rng.standard_normal(n)
        terms = _chain.observer_terms(params, q, dq)
        pinocchio = (
            pin.computeGeneralizedGravity(model, data, q),
            pin.rnea(model, data, q, np.zeros(n), dq),
            pin.computeCoriolisMatrix(model, data, q, dq).T @ dq,
        )
        off = max(off, *(float(np.abs(np.array(a) - b).max()) for a, b in zip(terms, pinocchio, strict=True)))
        if not off <= AGREEMENT:
            return None
    return params
