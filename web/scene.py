"""The shared 3D scene of the operator page: arm, end-effector frame, set-point, force, workspace, world.

One ``ArmScene`` per page, built on ``server.scene`` (every client sees the same scene). ``update`` is
called by the page's single update thread, inside ``server.atomic()``, with the newest snapshot.
Positions are in base axes [m]; the scene's z is the base z.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pinocchio as pin
import viser
from viser.extras import ViserUrdf

from controller.kinematics import ArmModel
from controller.types import Snapshot
from hardware.world import Payload, Wall
from web.link_highlight import LinkHighlight

#: Length of the force arrow at the force limit [m].
ARROW_LENGTH_AT_LIMIT_M = 0.5
GHOST_RGB = (80, 160, 255)
WALL_RGB = (200, 80, 80)
PAYLOAD_RGB = (120, 120, 130)


def force_rgb(ratio: float) -> tuple[int, int, int]:
    """Green (0) -> yellow (0.5) -> red (>= 1) for |F| / force limit."""
    r = min(max(ratio, 0.0), 1.0)
    if r < 0.5:
        return (int(510 * r), 200, 40)
    return (255, int(200 * (1.0 - r) * 2.0), 40)


def force_arrow_points(origin_m: np.ndarray, force_n: np.ndarray, force_limit_n: float) -> np.ndarray:
    """Arrow from ``origin_m`` along the force, ARROW_LENGTH_AT_LIMIT_M long at the limit: shape (1, 2, 3)."""
    tip = origin_m + force_n * (ARROW_LENGTH_AT_LIMIT_M / force_limit_n)
    return np.array([[origin_m, tip]], dtype=np.float32)


def wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    q = pin.Quaternion(R)
    return np.array([q.w, q.x, q.y, q.z])


def _wall_wxyz(normal: np.ndarray) -> np.ndarray:
    """Rotation taking the box's local x axis (its thin side) to the wall normal."""
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(x, normal)
    s, c = float(np.linalg.norm(axis)), float(np.dot(x, normal))
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 0.0, 0.0, 1.0])
    axis = axis / s
    half = math.atan2(s, c) / 2.0
    return np.array([math.cos(half), *(axis * math.sin(half))])


def up_direction(gravity_m_s2: tuple[float, float, float]) -> str:
    """The scene's up axis: against gravity, e.g. '+z' for gravity (0, 0, -9.81)."""
    i = int(np.argmax(np.abs(gravity_m_s2)))
    return ("-" if gravity_m_s2[i] > 0 else "+") + "xyz"[i]


def _revolute_joint_frames(urdf: ViserUrdf, names: list[str]) -> list[tuple[Any, np.ndarray, np.ndarray, int]] | None:
    """(frame handle, joint origin (4, 4), unit axis (3,), index in q) per actuated joint, or None when a
    joint is not a plain revolute one (then ``update_cfg`` is used). Reads ViserUrdf's joint frames
    (viser 1.1: ``_joint_map_values`` / ``_joint_frames``, one visual tree)."""
    joints, frames = getattr(urdf, "_joint_map_values", None), getattr(urdf, "_joint_frames", None)
    if joints is None or frames is None or len(joints) != len(frames):
        return None
    out = []
    for joint, frame in zip(joints, frames, strict=True):
        if joint.name not in names:
            continue
        if joint.type not in ("revolute", "continuous") or joint.mimic is not None:
            return None
        origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
        axis = np.asarray(joint.axis, dtype=float)
        out.append((frame, origin, axis / np.linalg.norm(axis), names.index(joint.name)))
    return out if len(out) == len(names) else None


class ArmScene:
    """Scene nodes for one arm. ``kin`` is the page's own ArmModel (one pin.Data per thread)."""

    def __init__(self, server: viser.ViserServer, arm: ArmModel, force_limit_n: float) -> None:
        self.server = server
        self.kin = ArmModel(arm.pin_arm)
        self.force_limit_n = force_limit_n
        scene = server.scene
        desc = arm.description
        scene.set_up_direction(up_direction(desc.gravity_m_s2))  # type: ignore[arg-type]
        scene.configure_default_lights(cast_shadow=False)  # shadows cost a software-rendered browser dearly
        reach = desc.max_reach_m or 1.0
        plane: Literal["xy", "xz"] = "xy" if up_direction(desc.gravity_m_s2)[1] == "z" else "xz"
        scene.add_grid("/grid", width=2.5 * reach, height=2.5 * reach, plane=plane, cell_size=0.1, section_size=0.5)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "arm.urdf"
            path.write_text(arm.to_urdf())
            self.urdf = ViserUrdf(server, path, root_node_name="/arm")
        self.joint_names = self.urdf.get_actuated_joint_names()
        #: The contact detector's hit link in red (``web.link_highlight``; ViserUrdf's meshes, viser 1.1: ``_meshes``).
        self.hit = LinkHighlight(scene, list(getattr(self.urdf, "_meshes", ())), f"link{arm.nq}")
        q0 = arm.home_q_rad
        self.urdf.update_cfg(q0)  # places every frame once (fixed joints stay there)
        self._joints = _revolute_joint_frames(self.urdf, list(self.joint_names))
        T = self.kin.fk(q0)
        self.ee = scene.add_frame("/ee", axes_length=0.12, axes_radius=0.006, position=T[:3, 3])
        self.setpoint = scene.add_icosphere("/setpoint", radius=0.035, color=GHOST_RGB, opacity=0.45)
        self.anchor = scene.add_icosphere("/anchor", radius=0.012, color=(40, 40, 200), opacity=0.6)
        self.force = scene.add_arrows(
            "/force",
            force_arrow_points(T[:3, 3], np.zeros(3), force_limit_n),
            colors=force_rgb(0.0),
            shaft_radius=0.008,
            head_radius=0.02,
            head_length=0.04,
        )
        self.spring = scene.add_line_segments(
            "/hand_spring", np.zeros((1, 2, 3), dtype=np.float32), colors=(250, 170, 30), thickness=0.006, visible=False
        )
        self._add_workspace(reach)
        self.wall = scene.add_box("/wall", color=WALL_RGB, dimensions=(0.01, 1.2, 1.2), opacity=0.35, visible=False)
        self.payload = scene.add_icosphere("/payload", radius=0.05, color=PAYLOAD_RGB, visible=False)

    def _add_workspace(self, reach_m: float) -> None:
        """The reach boundary around the shoulder: a wireframe sphere (spatial arm) or circle (planar)."""
        desc = self.kin.description
        center = np.zeros(3)
        if self.kin.nq >= 2:
            pin.forwardKinematics(self.kin.model, self.kin.data, self.kin.home_q_rad)
            center = self.kin.data.oMi[2].translation.copy()
        self.workspace: Any
        if all(desc.task_axes):
            self.workspace = self.server.scene.add_icosphere(
                "/workspace", radius=reach_m, color=(170, 170, 170), wireframe=True, opacity=0.15, position=center
            )
            return
        t = np.linspace(0.0, 2.0 * math.pi, 73)
        ring = np.stack(
            [center[0] + reach_m * np.cos(t), center[1] + reach_m * np.sin(t), np.full_like(t, center[2])], 1
        )
        segs = np.stack([ring[:-1], ring[1:]], axis=1).astype(np.float32)
        self.workspace = self.server.scene.add_line_segments(
            "/workspace", segs, colors=(150, 150, 150), thickness=0.004
        )

    def set_q(self, q: np.ndarray) -> None:
        """Pose the arm at q [rad] (nq,): each revolute joint frame = its URDF origin x Rot(axis, q_i).

        The same transforms as ``ViserUrdf.update_cfg``, without yourdfpy's scene-graph update (1.6 ms
        per call here, on the page's thread beside the 1 kHz loop); falls back to it for other joints."""
        if self._joints is None:
            self.urdf.update_cfg(q)
            return
        for frame, origin, axis, i in self._joints:
            T = origin[:3, :3] @ pin.AngleAxis(float(q[i]), axis).matrix()
            frame.wxyz = wxyz_from_matrix(T)

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        return self.kin.position(q)

    def update(self, snap: Snapshot, hand_target_m: np.ndarray | None) -> None:
        """Move the arm and markers to ``snap``; draw the hand spring while a drag is active."""
        q = np.asarray(snap.arm.q_rad)
        self.set_q(q)
        T = self.kin.fk(q)
        p = T[:3, 3]
        self.ee.position = p
        self.ee.wxyz = wxyz_from_matrix(T[:3, :3])
        self.setpoint.position = np.asarray(snap.step.setpoint_m)
        self.anchor.position = np.asarray(snap.step.anchor_m)
        f = np.asarray(snap.step.force_n)
        self.force.points = force_arrow_points(p, f, self.force_limit_n)
        f_abs = float(np.linalg.norm(f))
        self.force.colors = np.array(force_rgb(f_abs / self.force_limit_n), dtype=np.uint8)
        self.force.visible = f_abs > 0.5
        if hand_target_m is not None:
            self.spring.points = np.array([[p, hand_target_m]], dtype=np.float32)
        self.spring.visible = hand_target_m is not None
        self.payload.position = p

    def show_world(self, wall: Wall | None, payload: Payload | None) -> None:
        """Show the wall (when enabled) and the payload (when heavier than 0)."""
        if wall is not None and wall.enabled:
            n = np.asarray(wall.normal, dtype=float)
            self.wall.position = np.asarray(wall.point_m) + n * 0.005
            self.wall.wxyz = _wall_wxyz(n)
        self.wall.visible = bool(wall is not None and wall.enabled)
        mass = payload.mass_kg if payload is not None else 0.0
        if mass > 0:
            self.payload.scale = max(0.4, min(2.0, (mass / 2.0) ** (1.0 / 3.0)))
        self.payload.visible = mass > 0
