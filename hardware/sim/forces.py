"""Forces of the simulated world on the hand, from a ``SimWorld`` value, in base axes [N].

``WorldForces`` is the world compiled into Python floats once per change (the physics loop evaluates it
every sub-step without touching the frozen dataclasses again). Each force is, bit for bit, the numpy
expression it replaced (``k (target - p) - c v``; the wall's depth and rate as the dot products
``n . (p - point)``, ``n . v`` summed x, y, z in order, as numpy's 3-element dot does here).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hardware.base import frozen_array
from hardware.values import Vec3
from hardware.world import SimWorld


class WorldForces:
    """The world's forces on the hand. ``gravity_m_s2`` (3,): for the payload's weight.

    Vectors are 3-tuples of floats (the physics evaluates these every sub-step; 3-element numpy arithmetic
    costs ten times as much); inputs may be any 3-sequences of floats [m], [m/s].
    """

    def __init__(self, world: SimWorld, gravity_m_s2: np.ndarray) -> None:
        self.world = world
        f = world.force
        self.push_n = _vec3(f.force_n)
        self.push_start_s = f.start_s
        self.push_end_s = math.inf if f.duration_s is None else f.start_s + f.duration_s
        self.has_push = f.link is None and any(self.push_n)  # on the hand (on a link: ``links``)
        s = world.spring
        self.has_spring = s.target_m is not None
        self.spring_target_m = (0.0, 0.0, 0.0) if s.target_m is None else _vec3(s.target_m)
        self.spring_k = s.stiffness_n_per_m
        self.spring_c = s.damping_ns_per_m
        w = world.wall
        self.has_wall = w.enabled
        self.wall_point_m = _vec3(w.point_m)
        self.wall_normal = _vec3(w.normal)
        self.wall_k = w.stiffness_n_per_m
        self.wall_c = w.damping_ns_per_m
        self.payload_kg = world.payload.mass_kg
        self.weight_n = self.payload_kg * np.asarray(gravity_m_s2, dtype=float)
        self.weight_frozen_n = frozen_array(self.weight_n)
        self.weight_vec_n = _vec3(self.weight_n)
        #: True when a push on a link or the obstacle may act (``hardware.sim.link_contact``, through Python).
        self.has_links = (f.link is not None and any(f.force_n)) or world.obstacle.enabled
        #: True when a push, a spring or a wall may act on the hand.
        self.on_hand = self.has_push or self.has_spring or self.has_wall
        #: True when something other than the payload may push the arm (the Jacobian is needed).
        self.any_contact = self.on_hand or self.has_links
        #: True when a force depends on the arm's motion (a spring, a wall, the obstacle) or acts on a link: the
        #: physics evaluates the contacts in Python (``ArmPhysics._add_contact``).
        self.needs_motion = self.has_spring or self.has_wall or self.has_links

    def push(self, t_s: float) -> Vec3 | None:
        """The person's push at sim time t [N] (3,), or None when not acting."""
        if self.has_push and self.push_start_s <= t_s < self.push_end_s:
            return self.push_n
        return None

    def spring(self, p_m: Sequence[float], v_m_s: Sequence[float]) -> Vec3 | None:
        """The hand spring's force [N] (3,), or None when released."""
        if not self.has_spring:
            return None
        k, c, (x, y, z) = self.spring_k, self.spring_c, self.spring_target_m
        return (k * (x - p_m[0]) - c * v_m_s[0], k * (y - p_m[1]) - c * v_m_s[1], k * (z - p_m[2]) - c * v_m_s[2])

    def wall(self, p_m: Sequence[float], v_m_s: Sequence[float]) -> Vec3 | None:
        """The wall's contact force [N] (3,) along -normal (pushes only), or None without contact."""
        if not self.has_wall:
            return None
        (nx, ny, nz), (x, y, z) = self.wall_normal, self.wall_point_m
        depth = nx * (p_m[0] - x) + ny * (p_m[1] - y) + nz * (p_m[2] - z)
        if depth <= 0.0:
            return None
        rate = nx * v_m_s[0] + ny * v_m_s[1] + nz * v_m_s[2]
        push = max(self.wall_k * depth + self.wall_c * rate, 0.0)
        return (-push * nx, -push * ny, -push * nz)

    def contact(self, t_s: float, p_m: Sequence[float], v_m_s: Sequence[float]) -> tuple[Vec3, Vec3]:
        """(person + spring + wall force, wall force) on the hand [N], each (3,) (payload weight excluded)."""
        tx = ty = tz = 0.0
        wall = (0.0, 0.0, 0.0)
        f = self.push(t_s) if self.has_push else None
        if f is not None:
            tx, ty, tz = tx + f[0], ty + f[1], tz + f[2]
        f = self.spring(p_m, v_m_s) if self.has_spring else None
        if f is not None:
            tx, ty, tz = tx + f[0], ty + f[1], tz + f[2]
        f = self.wall(p_m, v_m_s) if self.has_wall else None
        if f is not None:
            tx, ty, tz = tx + f[0], ty + f[1], tz + f[2]
            wall = f
        return (tx, ty, tz), wall


def _vec3(values: Sequence[float] | np.ndarray) -> Vec3:
    x, y, z = (float(v) for v in values)
    return (x, y, z)
