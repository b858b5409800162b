"""An arm's pinocchio model as a serial chain of revolute joints for the compiled kinematics (``controller._chain``).

``chain_params(model, ee_frame_id)`` packs the chain (``hardware.chain.pack_chain``; ``hardware/chain.h`` gives the
layout) when the model is one (revolute joints in a row, the end-effector frame on the last). It then checks the
compiled kinematics against pinocchio's at seeded poses across the joint range: position, Jacobian and orientation,
and the momentum observer's dynamics terms (``observer_terms``: g(q), M(q) dq + g(q), C(q, dq)^T dq at seeded
velocities) within ``AGREEMENT`` (they agree to rounding, ~1e-15); a model that is not such a chain, or disagrees,
gets None and ``ArmModel`` keeps pinocchio's calls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import controller._chain as _chain
from hardware.chain import check_range, pack_chain

#: Largest difference from pinocchio accepted at the check [m, m/rad, 1, N m] (rounding is ~1e-15).
AGREEMENT = 1e-11
#: Poses of the check (seeded, uniform within the joint limits clipped to +-pi).
CHECK_POSES = 8


def chain_params(model: pin.Model, ee_frame_id: int) -> np.ndarray | None:
    """The chain of ``model`` to the end-effector frame for ``controller._chain``, checked; None when it is none."""
    params = pack_chain(model, ee_frame_id)
    if params is None:
        return None
    data = model.createData()
    rng = np.random.default_rng(0)
    lo, hi = check_range(model)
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
