"""A pinocchio model as the C kernels' serial chain of revolute joints (``hardware/chain.h`` gives the layout).

``pack_chain(model, ee_frame_id)`` packs the model when it is one: every joint revolute about a fixed axis
(pinocchio's RX, RY, RZ or RevoluteUnaligned), each the child of the one before, the end-effector frame on the last;
else None. Whoever uses a chain checks its results against pinocchio's before trusting it
(``controller.chain.chain_params`` for the controller's kinematics, ``hardware.sim.dynamics`` for the simulator's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _axis(joint: pin.JointModel) -> tuple[float, float, float] | None:
    name = joint.shortname()
    if name in _AXES:
        return _AXES[name]
    if name == "JointModelRevoluteUnaligned":
        a = np.asarray(joint.extract().axis, dtype=float)
        return (float(a[0]), float(a[1]), float(a[2]))
    return None


def check_range(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) [rad]: where a chain's check against pinocchio draws its poses, the joint limits clipped to +-pi."""
    return np.maximum(model.lowerPositionLimit, -np.pi), np.minimum(model.upperPositionLimit, np.pi)


def pack_chain(model: pin.Model, ee_frame_id: int, armature_kg_m2: Sequence[float] | None = None) -> np.ndarray | None:
    """The chain of ``model`` to the frame ``ee_frame_id`` as a read-only float64 array, with each joint's armature
    [kg m^2] appended when given (the simulator's ABA reads it); None when the model is not such a chain."""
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
    if armature_kg_m2 is not None:
        if len(armature_kg_m2) != n:
            raise ValueError(f"armature_kg_m2 must have {n} values, got {len(armature_kg_m2)}")
        values += [float(a) for a in armature_kg_m2]
    params = np.array(values)
    params.setflags(write=False)
    return params
