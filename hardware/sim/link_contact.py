"""Contacts on any link of the simulated arm: a push on one link (``ExternalForce.link``) and the fixed obstacle
(``Obstacle``), as joint torques J_point^T f (``ArmPhysics._add_contact``, every physics sub-step while either acts).

Link i is the body joint i moves (pinocchio joint i, the URDF's ``link{i}``); its capsule is the segment from joint
i's origin to joint i+1's (the last link's: to the tool point) with radius ``LINK_RADIUS_M``. For the sphere, the
point of each segment closest to its centre; for the plane, the segment's deepest end (its middle when both are as
deep); the penetration is the obstacle's reach past the capsule's surface, the push stiffness times it plus damping
on its rate, along the contact normal, never a pull. The force on link k acts on joint i <= k as
tau_i = z_i . ((p - o_i) x f) (z_i, o_i: joint i's axis and origin, base axes), the transpose of the point's linear
Jacobian; the joints beyond k take nothing. The push's point and the sphere's force lie on one line through the
segment point, so the torques are the same for the point on the capsule's surface that ``LinkContact`` reports.

Arithmetic on Python floats from one ``pin.forwardKinematics`` (its own ``pin.Data``: the dynamics' is untouched).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from hardware.model import LINK_RADIUS_M
from hardware.values import Vec3
from hardware.world import LINK_NAMES, SimWorld

ContactSource = Literal["push", "obstacle"]
#: One contact as the sub-steps use it: (link 1..n, point [m], force [N], depth [m], source); base axes.
Touch = tuple[int, Vec3, Vec3, float, ContactSource]


@dataclass(frozen=True)
class LinkContact:
    """What acts on one link at an instant: ``force_n`` [N] at ``point_m`` [m] (base axes; the obstacle's on the
    capsule's surface), ``depth_m`` the obstacle's penetration (0 for a push)."""

    link: str
    source: ContactSource
    point_m: Vec3
    force_n: Vec3
    depth_m: float


class LinkContacts:
    """The world's link push and obstacle compiled for one arm model (``model``: kinematics only). ValueError when the
    push names a link the arm does not have. ``active``: something may act on a link."""

    def __init__(self, model: pin.Model, ee_frame_id: int, world: SimWorld) -> None:
        self.model, self.data, self.nq = model, model.createData(), model.nq
        self.ee_frame_id, self.world = ee_frame_id, world
        tool = model.frames[ee_frame_id]
        if tool.parentJoint != model.nq:
            raise ValueError("the end-effector frame must hang on the last joint")
        self.tool_m = _vec3(tool.placement.translation)
        poses = [self.data.oMi[i] for i in range(1, self.nq + 1)]  # live references into data (kept while it is)
        #: Per joint: (its origin, its rotation, the rotation's z column) as live views of what kinematics left there.
        self._views = [(M.translation, M.rotation, M.rotation[:, 2]) for M in poses]
        f, ob = world.force, world.obstacle
        k = f.link_index()
        if k is not None and k > self.nq:
            raise ValueError(f"link must be one of {', '.join(LINK_NAMES[: self.nq])} (this arm's), got {f.link!r}")
        self.push_link = k if k is not None and any(f.force_n) else 0  # 0: no link push
        self.push_n, self.push_point_m = f.force_n, f.point_m
        self.push_start_s = f.start_s
        self.push_end_s = math.inf if f.duration_s is None else f.start_s + f.duration_s
        self.obstacle = ob.shape if ob.enabled else None
        self.center_m, self.reach_m = ob.center_m, ob.radius_m + LINK_RADIUS_M
        self.plane_m, self.normal = ob.point_m, ob.normal
        self.k, self.c = ob.stiffness_n_per_m, ob.damping_ns_per_m
        self.active = self.push_link > 0 or self.obstacle is not None

    def add_torques(self, tau: list[float], t_s: float, q: np.ndarray, v: Sequence[float]) -> None:
        """Add (in place) J_point^T f of every contact at joint state (q, v) at sim time t to tau."""
        frames = self._frames(q)
        for k, p, f, _, _ in self._touches(t_s, frames, v):
            for i in range(k):
                (ox, oy, oz), (zx, zy, zz) = frames[i]
                rx, ry, rz = p[0] - ox, p[1] - oy, p[2] - oz
                tau[i] += zx * (ry * f[2] - rz * f[1]) + zy * (rz * f[0] - rx * f[2]) + zz * (rx * f[1] - ry * f[0])

    def contacts(self, t_s: float, q: np.ndarray, v: Sequence[float]) -> tuple[LinkContact, ...]:
        """The contacts at joint state (q, v) at sim time t, as values (the sphere's and the plane's point moved to
        the capsule's surface)."""
        out = []
        for k, p, f, depth, source in self._touches(t_s, self._frames(q), v):
            if source == "obstacle":
                push = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
                if push > 0.0:
                    s = LINK_RADIUS_M / push
                    p = (p[0] - s * f[0], p[1] - s * f[1], p[2] - s * f[2])
            out.append(LinkContact(LINK_NAMES[k - 1], source, p, f, depth))
        return tuple(out)

    def _frames(self, q: np.ndarray) -> list[tuple[Vec3, Vec3]]:
        """(origin [m], z axis) of joints 1..n in base axes, then (the tool point, the last z axis)."""
        pin.forwardKinematics(self.model, self.data, q)
        frames: list[tuple[Vec3, Vec3]] = [(o.tolist(), z.tolist()) for o, _, z in self._views]
        o, z = frames[-1]
        frames.append((self._in_link(self.nq, o, self.tool_m), z))
        return frames

    def _in_link(self, k: int, origin: Vec3, point_m: Vec3) -> Vec3:
        """Base-axes position [m] of ``point_m`` given in link k's frame (its origin at ``origin``)."""
        px, py, pz = point_m
        if px == py == pz == 0.0:
            return origin
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._views[k - 1][1].tolist()
        x, y, z = origin
        return (
            x + r00 * px + r01 * py + r02 * pz,
            y + r10 * px + r11 * py + r12 * pz,
            z + r20 * px + r21 * py + r22 * pz,
        )

    def _touches(self, t_s: float, frames: list[tuple[Vec3, Vec3]], v: Sequence[float]) -> list[Touch]:
        touches: list[Touch] = []
        k = self.push_link
        if k and self.push_start_s <= t_s < self.push_end_s:
            touches.append((k, self._in_link(k, frames[k - 1][0], self.push_point_m), self.push_n, 0.0, "push"))
        if self.obstacle is not None:
            for link in range(1, self.nq + 1):
                touch = self._obstacle(link, frames, v)
                if touch is not None:
                    touches.append(touch)
        return touches

    def _obstacle(self, k: int, frames: list[tuple[Vec3, Vec3]], v: Sequence[float]) -> Touch | None:
        """The obstacle's contact with link k's capsule, or None."""
        (ax, ay, az), (bx, by, bz) = frames[k - 1][0], frames[k][0]
        ux, uy, uz = bx - ax, by - ay, bz - az
        if self.obstacle == "sphere":
            cx, cy, cz = self.center_m
            length2 = ux * ux + uy * uy + uz * uz
            t = (
                0.0
                if length2 < 1e-18
                else min(max(((cx - ax) * ux + (cy - ay) * uy + (cz - az) * uz) / length2, 0.0), 1.0)
            )
            p = (ax + t * ux, ay + t * uy, az + t * uz)
            dx, dy, dz = p[0] - cx, p[1] - cy, p[2] - cz
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            depth = self.reach_m - d
            if depth <= 0.0:
                return None
            n = (dx / d, dy / d, dz / d) if d > 1e-12 else (0.0, 0.0, 1.0)  # the centre on the axis: push up
        else:
            (nx, ny, nz), (x, y, z) = self.normal, self.plane_m
            da, db = nx * (ax - x) + ny * (ay - y) + nz * (az - z), nx * (bx - x) + ny * (by - y) + nz * (bz - z)
            t = 0.0 if da > db else 1.0 if db > da else 0.5
            p = (ax + t * ux, ay + t * uy, az + t * uz)
            depth = max(da, db) + LINK_RADIUS_M
            if depth <= 0.0:
                return None
            n = (-nx, -ny, -nz)
        vx, vy, vz = self._point_velocity(k, p, frames, v)
        rate = -(n[0] * vx + n[1] * vy + n[2] * vz)  # both shapes: the depth grows as the point moves along -n
        push = max(self.k * depth + self.c * rate, 0.0)
        if push == 0.0:
            return None
        return (k, p, (push * n[0], push * n[1], push * n[2]), depth, "obstacle")

    @staticmethod
    def _point_velocity(k: int, p: Vec3, frames: list[tuple[Vec3, Vec3]], v: Sequence[float]) -> Vec3:
        """Velocity [m/s] of point p of link k: the sum over joints i <= k of (z_i x (p - o_i)) v_i."""
        vx = vy = vz = 0.0
        for i in range(k):
            (ox, oy, oz), (zx, zy, zz) = frames[i]
            rx, ry, rz, w = p[0] - ox, p[1] - oy, p[2] - oz, v[i]
            vx, vy, vz = vx + (zy * rz - zz * ry) * w, vy + (zz * rx - zx * rz) * w, vz + (zx * ry - zy * rx) * w
        return vx, vy, vz


def _vec3(values: Sequence[float] | np.ndarray) -> Vec3:
    x, y, z = (float(c) for c in values)
    return (x, y, z)
