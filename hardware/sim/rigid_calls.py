"""The rigid-body calls the simulated arm makes per sub-step and per period: ABA, the hand's Jacobian and pose.

``rigid_calls(model, data, ee_frame_id)`` gives them as (function, arguments) tuples, the form the C kernel
(hardware/sim/_kernel.c) and the Python periods call them in: pinocchio's (``aba``, ``computeFrameJacobian``,
``framesForwardKinematics``, the pose then read from ``data.oMf``), or, when the model is a chain of revolute joints
(``hardware.chain.pack_chain``) whose compiled dynamics and kinematics (hardware/sim/_aba.h) agree with pinocchio's at
seeded states, the compiled ones: the same arithmetic to rounding without a boost.python call each (~2 us per ABA,
~1 us per Jacobian: most of the simulator's physics time), and the kernel runs them without calling back into
Python at all.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

import hardware.sim._kernel as _kernel
from hardware.chain import check_range, pack_chain

#: Largest difference from pinocchio accepted at the check: accelerations relative to max(1, |ddq|); positions [m],
#: Jacobian [m/rad, 1] and rotation absolute (rounding is ~1e-15).
AGREEMENT = 1e-10
#: States of the check (seeded: poses within the limits clipped to +-pi, velocities and torques around the tick's).
CHECK_STATES = 8


class RigidCalls(NamedTuple):
    """One arm's calls (module doc). Each is (function, its arguments) and returns what pinocchio's returns."""

    #: (aba, 5 arguments: the last three the arm's q, v and torque arrays) -> ddq (nq,)
    aba: tuple[Any, ...]
    #: (jacobian, 5 arguments: the second the arm's q) -> a new (6, nq) Jacobian, LOCAL_WORLD_ALIGNED; pose in views
    jacobian: tuple[Any, ...]
    #: (kinematics, 3 arguments) -> the hand's pose into ``ee_views`` only
    kinematics: tuple[Any, ...]
    #: The hand's position (3,) and the transpose of its rotation (3, 3), as the last call left them (live arrays).
    ee_views: tuple[np.ndarray, np.ndarray]


def rigid_calls(
    model: pin.Model, data: pin.Data, ee_frame_id: int, q: np.ndarray, v: np.ndarray, tau: np.ndarray
) -> RigidCalls:
    """The calls for ``model`` (with ``data``) on the arm's state arrays ``q``, ``v`` and ``tau`` (module doc)."""
    chain = pack_chain(model, ee_frame_id, model.armature.tolist())
    if chain is not None and _agrees(chain, model, data, ee_frame_id):
        n = model.nq
        p, RT = np.zeros(3), np.zeros((3, 3))
        return RigidCalls(
            aba=(_kernel.aba, chain, np.zeros(n), q, v, tau),
            jacobian=(_kernel.hand, chain, q, p, RT, np.zeros((6, n))),
            kinematics=(_kernel.position, chain, q, (p, RT)),
            ee_views=(p, RT),
        )
    pose = data.oMf[ee_frame_id]  # a live reference into data (kept while data is)
    return RigidCalls(
        aba=(pin.aba, model, data, q, v, tau),
        jacobian=(pin.computeFrameJacobian, model, data, q, ee_frame_id, pin.LOCAL_WORLD_ALIGNED),
        kinematics=(pin.framesForwardKinematics, model, data, q),
        ee_views=(pose.translation, pose.rotation.T),
    )


def _agrees(chain: np.ndarray, model: pin.Model, data: pin.Data, ee_frame_id: int) -> bool:
    """Whether the compiled ABA, pose and Jacobian of ``chain`` match pinocchio's at ``CHECK_STATES`` seeded states."""
    rng = np.random.default_rng(0)
    n = model.nq
    lo, hi = check_range(model)
    out, p, RT, like = np.zeros(n), np.zeros(3), np.zeros((3, 3)), np.zeros((6, n))
    for _ in range(CHECK_STATES):
        q, v, tau = rng.uniform(lo, hi), rng.standard_normal(n), 20.0 * rng.standard_normal(n)
        ddq = pin.aba(model, data, q, v, tau)
        ours = _kernel.aba(chain, out, q, v, tau)
        J = _kernel.hand(chain, q, p, RT, like)
        J_pin = pin.computeFrameJacobian(model, data, q, ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
        pose = data.oMf[ee_frame_id]
        off = max(np.abs(J - J_pin).max(), np.abs(p - pose.translation).max(), np.abs(RT.T - pose.rotation).max())
        if not (np.abs(ours - ddq).max() <= AGREEMENT * max(1.0, np.abs(ddq).max()) and off <= AGREEMENT):
            return False
    return True
