"""Forward kinematics, Jacobian and gravity of an arm, on its pinocchio model.

``workpartner_arm()`` is the thesis' table 3.2; ``simpartner_arm(l1_m, l2_m)`` the planar 2-link arm of
section 3.4.1. The description and the pinocchio model come from ``hardware`` (the bottom layer);
this module adds the computations the controller needs. An ``ArmModel`` owns one ``pin.Data``: use one
model per thread. The hot path's kinematics (``position_and_jacobian``) run compiled for a serial chain of revolute
joints (``controller.chain``: every arm here), pinocchio's otherwise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

import controller._chain as _chain
from controller.chain import chain_params
from hardware.base import frozen_array
from hardware.description import ArmDescription, Tool, simpartner_description, workpartner_description
from hardware.model import PinocchioArm, build_pinocchio_arm

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class ArmModel:
    """Kinematics of one arm. q: joint positions [rad], shape (nq,)."""

    def __init__(self, arm: PinocchioArm) -> None:
        self.pin_arm = arm
        self.description: ArmDescription = arm.description
        self.model = arm.model
        self.data = arm.model.createData()
        self.ee_frame_id = arm.ee_frame_id
        self.nq: int = arm.model.nq
        self.q_min_rad = np.array([j.q_min_rad for j in self.description.joints])
        self.q_max_rad = np.array([j.q_max_rad for j in self.description.joints])
        self.max_speed_rad_s = np.array([j.max_speed_rad_s for j in self.description.joints])
        self.task_axes = np.array(self.description.task_axes, dtype=bool)
        #: Rotor inertia seen at each joint, N^2 J_rotor [kg m^2] (nq,): part of the mass matrix.
        self.reflected_inertia_kg_m2 = np.array([j.reflected_inertia_kg_m2 for j in self.description.joints])
        #: The rows of the task axes in a Jacobian's translational part (x, y, z; the planar arm: x, y).
        self.task_rows: tuple[int, ...] = tuple(int(i) for i in np.flatnonzero(self.task_axes))
        #: Zeros (nq,), read-only (RNEA's velocity for M dq).
        self.zero_nq = np.zeros(self.nq)
        self.zero_nq.setflags(write=False)
        #: The end-effector's orientation R_base_ee (3, 3) at the last ``position_and_jacobian`` (updated in place).
        self.ee_rotation = np.eye(3)
        #: The compiled chain (``controller.chain``), or None: pinocchio's calls.
        self.chain = chain_params(self.model, self.ee_frame_id)

    @classmethod
    def from_description(cls, desc: ArmDescription) -> ArmModel:
        return cls(build_pinocchio_arm(desc))

    @classmethod
    def from_urdf(cls, path: str | Path, ee_frame: str, gravity_m_s2: tuple[float, float, float]) -> ArmModel:
        """An arm from a URDF file (kinematics and inertias only; drive parameters need a description)."""
        model = pin.buildModelFromUrdf(str(path))
        model.gravity.linear = np.array(gravity_m_s2, dtype=float)
        from hardware.description import JointSpec, LinkInertia

        link = LinkInertia(0.0, (0.0, 0.0, 0.0), ((0.0, 0.0, 0.0),) * 3)  # type: ignore[arg-type]
        joints = tuple(
            JointSpec(
                name=model.names[i + 1], alpha_prev_rad=0.0, a_prev_m=0.0, d_m=0.0, theta_offset_rad=0.0,
                q_min_rad=float(model.lowerPositionLimit[i]), q_max_rad=float(model.upperPositionLimit[i]),
                max_speed_rad_s=float(model.velocityLimit[i]), gear_ratio=1.0, efficiency=1.0,
                torque_constant_nm_per_a=1.0, rated_current_a=1.0, peak_current_a=1.0,
                rotor_inertia_kg_m2=0.0, coulomb_friction_nm=0.0, viscous_friction_nm_s_per_rad=0.0,
                encoder_counts_per_motor_rev=1, direction=1, zero_offset_counts=0, link=link,
            )
            for i in range(model.nq)
        )  # fmt: skip
        home = tuple(float(np.clip(0.0, j.q_min_rad, j.q_max_rad)) for j in joints)
        desc = ArmDescription(
            name=model.name, joints=joints, gravity_m_s2=gravity_m_s2, home_q_rad=home, task_axes=(True,) * 3
        )
        urdf = Path(path).read_text()
        return cls(PinocchioArm(desc, model, model.getFrameId(ee_frame), urdf))

    # --- kinematics -------------------------------------------------------------------------------
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Homogeneous transform base -> end-effector, T_base_ee, shape (4, 4)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee_frame_id].homogeneous.copy()

    def position(self, q: np.ndarray) -> np.ndarray:
        """End-effector position in base axes [m], shape (3,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee_frame_id].translation.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian at the end-effector origin in base axes, rows (vx, vy, vz, wx, wy, wz), shape (6, nq)."""
        return pin.computeFrameJacobian(
            self.model, self.data, q, self.ee_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )

    def position_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position [m] (3,), read-only; J (6, nq)), new arrays, in one kinematics pass: the hot-path call (compiled
        for a chain). The pass also leaves the end-effector's orientation in ``ee_rotation``."""
        if self.chain is not None:
            J = np.empty((6, self.nq))
            return np.frombuffer(_chain.fk(self.chain, q, None, J, self.ee_rotation)), J  # type: ignore[arg-type]
        J = pin.computeFrameJacobian(self.model, self.data, q, self.ee_frame_id, _LWA)
        pin.updateFramePlacement(self.model, self.data, self.ee_frame_id)
        placement = self.data.oMf[self.ee_frame_id]
        self.ee_rotation[:] = placement.rotation
        return frozen_array(placement.translation), J

    def rotation(self, q: np.ndarray) -> np.ndarray:
        """Orientation of the end-effector in base axes, R_base_ee, shape (3, 3)."""
        return self.fk(q)[:3, :3]

    # --- dynamics ---------------------------------------------------------------------------------
    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Joint torques that hold the arm (without payload) against gravity [N m], shape (nq,)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) with the reflected rotor inertias on the diagonal [kg m^2], (nq, nq)."""
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        M[np.diag_indices(self.nq)] += self.reflected_inertia_kg_m2
        return M

    def momentum(self, q: np.ndarray, dq: np.ndarray, gravity_nm: np.ndarray) -> np.ndarray:
        """Generalised momentum p = M(q) dq [N m s] (nq,), rotor inertias included; ``gravity_nm`` is
        g(q) (the hot path has it already): RNEA with zero velocity and dq as acceleration is M dq + g."""
        out: np.ndarray = pin.rnea(self.model, self.data, q, self.zero_nq, dq) - gravity_nm
        out += self.reflected_inertia_kg_m2 * dq
        return out

    def coriolis_transpose_velocity(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq)^T dq [N m] (nq,): with dM/dt = C + C^T, the momentum p = M dq obeys
        dp/dt = tau_motor + tau_ext - tau_friction - g(q) + C^T dq."""
        C = pin.computeCoriolisMatrix(self.model, self.data, q, dq)
        out: np.ndarray = C.T @ dq
        return out

    def payload_gravity_torque(self, q: np.ndarray, mass_kg: float) -> np.ndarray:
        """Joint torques that hold a point mass at the end-effector against gravity [N m], shape (nq,)."""
        J = self.jacobian(q)
        weight_n = mass_kg * np.array(self.description.gravity_m_s2)
        return -(J[:3].T @ weight_n)

    # --- description ------------------------------------------------------------------------------
    def clip_to_limits(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.q_min_rad, self.q_max_rad)

    def within_limits(self, q: np.ndarray, margin_rad: float = 0.0) -> bool:
        return bool(np.all(q >= self.q_min_rad + margin_rad) and np.all(q <= self.q_max_rad - margin_rad))

    @property
    def home_q_rad(self) -> np.ndarray:
        return np.array(self.description.home_q_rad, dtype=float)

    def to_urdf(self) -> str:
        """This arm as URDF text, so the browser and other tools show exactly this arm."""
        return self.pin_arm.urdf


def workpartner_arm(tool: Tool | None = None) -> ArmModel:
    """The 5-joint WorkPartner arm of table 3.2; end-effector = frame 5 unless a tool is passed."""
    return ArmModel.from_description(workpartner_description(tool))


def simpartner_arm(l1_m: float = 0.3, l2_m: float = 0.3) -> ArmModel:
    """The planar 2-link SimPartner arm (section 3.4.1), moving in base x-y, gravity along -y."""
    return ArmModel.from_description(simpartner_description(l1_m, l2_m))


def arm_by_name(name: str) -> ArmModel:
    """``workpartner`` or ``simpartner``; ValueError naming the parameter otherwise."""
    if name == "workpartner":
        return workpartner_arm()
    if name == "simpartner":
        return simpartner_arm()
    raise ValueError(f"arm must be 'workpartner' or 'simpartner', got {name!r}")
