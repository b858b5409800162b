"""URDF and pinocchio model built from an ``ArmDescription``: one source for sim, drives and controller.

The URDF is generated from the modified-DH table (joint origins), with the link inertias of the
description and simple visual geometry (a cylinder per link, a housing per joint), so that the
browser, pinocchio and any other tool see exactly the same arm. The end-effector is the frame
``EE_FRAME`` at the tool offset from the last joint frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hardware.description import ArmDescription, JointSpec

EE_FRAME = "ee"
#: Radius of each link's cylinder [m]: the URDF's visual, and the capsule the simulated obstacle touches.
LINK_RADIUS_M = 0.035


def _rot_x(alpha: float) -> np.ndarray:
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def joint_placement(j: JointSpec) -> tuple[np.ndarray, np.ndarray]:
    """Placement of joint frame i in frame i-1 at q = 0: (R (3, 3), p [m] (3,)).

    {i-1}T_i = RotX(alpha) TransX(a) RotZ(theta) TransZ(d) = [RotX(alpha) TransX(a) TransZ(d)] RotZ(theta).
    The theta offset is folded into the rotation.
    """
    R = _rot_x(j.alpha_prev_rad)
    p = np.array([j.a_prev_m, 0.0, 0.0]) + R @ np.array([0.0, 0.0, j.d_m])
    c, s = math.cos(j.theta_offset_rad), math.sin(j.theta_offset_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R @ Rz, p


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    r = pin.rpy.matrixToRpy(R)
    return float(r[0]), float(r[1]), float(r[2])


def _fmt(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _segment_visual(p_from: np.ndarray, p_to: np.ndarray, radius_m: float, color: str) -> str:
    """A cylinder from p_from to p_to (in the link frame), as a URDF <visual>."""
    v = p_to - p_from
    length = float(np.linalg.norm(v))
    if length < 1e-6:
        return ""
    mid = (p_from + p_to) / 2.0
    z = v / length
    # Rotation taking the cylinder's z axis to v.
    axis = np.cross([0.0, 0.0, 1.0], z)
    sin_a, cos_a = float(np.linalg.norm(axis)), float(z[2])
    R = np.eye(3) if sin_a < 1e-9 else pin.AngleAxis(math.atan2(sin_a, cos_a), axis / sin_a).matrix()
    if sin_a < 1e-9 and cos_a < 0:
        R = _rot_x(math.pi)
    return (
        f'<visual><origin xyz="{_fmt(mid)}" rpy="{_fmt(_rpy(R))}"/>'
        f'<geometry><cylinder radius="{radius_m}" length="{length:.9g}"/></geometry>'
        f'<material name="{color}"/></visual>'
    )


def arm_urdf(desc: ArmDescription) -> str:
    """The arm as a URDF string: links ``base``, ``link1``..``linkN``, ``ee``; joints ``joint1``..``jointN``."""
    colors = (
        '<material name="grey"><color rgba="0.55 0.58 0.62 1"/></material>'
        '<material name="orange"><color rgba="0.93 0.47 0.13 1"/></material>'
        '<material name="dark"><color rgba="0.2 0.22 0.25 1"/></material>'
    )
    parts = [f'<robot name="{desc.name}">', colors]
    parts.append(
        '<link name="base"><visual><origin xyz="0 0 -0.06" rpy="0 0 0"/>'
        '<geometry><cylinder radius="0.07" length="0.12"/></geometry><material name="dark"/></visual></link>'
    )
    n = desc.nq
    for i, j in enumerate(desc.joints, start=1):
        R, p = joint_placement(j)
        lo, hi = j.q_min_rad, j.q_max_rad
        parts.append(
            f'<joint name="joint{i}" type="revolute"><parent link="{"base" if i == 1 else f"link{i - 1}"}"/>'
            f'<child link="link{i}"/><origin xyz="{_fmt(p)}" rpy="{_fmt(_rpy(R))}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{j.torque_per_amp_nm * j.peak_current_a:.6g}" '
            f'velocity="{j.max_speed_rad_s:.6g}"/></joint>'
        )
        # Visual: the housing on the joint axis and a segment to the next joint (or the tool tip).
        if i < n:
            _, p_next = joint_placement(desc.joints[i])
        else:
            p_next = np.array(desc.tool.offset_m)
        inertia = j.link.inertia_kg_m2
        visuals = _segment_visual(np.array([0.0, 0.0, -0.05]), np.array([0.0, 0.0, 0.05]), 0.055, "orange")
        visuals += _segment_visual(np.zeros(3), p_next, LINK_RADIUS_M, "grey")
        parts.append(
            f'<link name="link{i}"><inertial><origin xyz="{_fmt(j.link.com_m)}" rpy="0 0 0"/>'
            f'<mass value="{j.link.mass_kg:.9g}"/>'
            f'<inertia ixx="{inertia[0][0]:.9g}" ixy="{inertia[0][1]:.9g}" ixz="{inertia[0][2]:.9g}" '
            f'iyy="{inertia[1][1]:.9g}" iyz="{inertia[1][2]:.9g}" izz="{inertia[2][2]:.9g}"/></inertial>'
            f"{visuals}</link>"
        )
    parts.append(
        f'<joint name="ee_joint" type="fixed"><parent link="link{n}"/><child link="{EE_FRAME}"/>'
        f'<origin xyz="{_fmt(desc.tool.offset_m)}" rpy="0 0 0"/></joint>'
    )
    tool_mass = desc.tool.mass_kg
    inertial = (
        f'<inertial><origin xyz="{_fmt(desc.tool.com_m)}" rpy="0 0 0"/><mass value="{tool_mass:.9g}"/>'
        f'<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
        if tool_mass > 0
        else ""
    )
    parts.append(f'<link name="{EE_FRAME}">{inertial}</link>')
    parts.append("</robot>")
    return "\n".join(parts)


@dataclass(frozen=True)
class PinocchioArm:
    """A pinocchio model of the arm and the id of its end-effector frame.

    ``model`` is shared and must not be modified; each user creates its own ``pin.Data`` with
    ``model.createData()`` (pin.Data is not thread-safe).
    """

    description: ArmDescription
    model: pin.Model
    ee_frame_id: int
    urdf: str


def build_pinocchio_arm(desc: ArmDescription) -> PinocchioArm:
    """Build the pinocchio model from the description's URDF, with the description's gravity."""
    urdf = arm_urdf(desc)
    model = pin.buildModelFromXML(urdf)
    model.gravity.linear = np.array(desc.gravity_m_s2, dtype=float)
    if model.nq != desc.nq:
        raise ValueError(f"pinocchio model has {model.nq} joints, description {desc.nq}")
    return PinocchioArm(description=desc, model=model, ee_frame_id=model.getFrameId(EE_FRAME), urdf=urdf)
