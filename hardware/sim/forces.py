"""Forces of the simulated world on the hand, from a ``SimWorld`` value, in base axes [N].

``WorldForces`` is the world compiled into numpy arrays once per change (the physics loop evaluates it
every sub-step without touching the frozen dataclasses again).
"""

from __future__ import annotations

import numpy as np

from hardware.base import frozen_array
from hardware.world import SimWorld


class WorldForces:
    """The world's forces on the hand. ``gravity_m_s2`` (3,): for the payload's weight."""

    def __init__(self, world: SimWorld, gravity_m_s2: np.ndarray) -> None:
        self.world = world
        f = world.force
        self.push_n = np.array(f.force_n, dtype=float)
        self.push_start_s = f.start_s
        self.push_end_s = np.inf if f.duration_s is None else f.start_s + f.duration_s
        self.has_push = bool(np.any(self.push_n))
        s = world.spring
        self.has_spring = s.target_m is not None
        self.spring_target_m = np.zeros(3) if s.target_m is None else np.array(s.target_m, dtype=float)
        self.spring_k = s.stiffness_n_per_m
        self.spring_c = s.damping_ns_per_m
        w = world.wall
        self.has_wall = w.enabled
        self.wall_point_m = np.array(w.point_m, dtype=float)
        self.wall_normal = np.array(w.normal, dtype=float)
        self.wall_k = w.stiffness_n_per_m
        self.wall_c = w.damping_ns_per_m
        self.payload_kg = world.payload.mass_kg
        self.weight_n = self.payload_kg * np.asarray(gravity_m_s2, dtype=float)
        self.weight_frozen_n = frozen_array(self.weight_n)

    @property
    def any_contact(self) -> bool:
        """True when something other than the payload may push the hand (the Jacobian is needed)."""
        return self.has_push or self.has_spring or self.has_wall

    def push(self, t_s: float) -> np.ndarray | None:
        """The person's push at sim time t [N] (3,), or None when not acting."""
        if self.has_push and self.push_start_s <= t_s < self.push_end_s:
            return self.push_n
        return None

    def spring(self, p_m: np.ndarray, v_m_s: np.ndarray) -> np.ndarray | None:
        """The hand spring's force [N] (3,), or None when released."""
        if not self.has_spring:
            return None
        return self.spring_k * (self.spring_target_m - p_m) - self.spring_c * v_m_s

    def wall(self, p_m: np.ndarray, v_m_s: np.ndarray) -> np.ndarray | None:
        """The wall's contact force [N] (3,) along -normal (pushes only), or None without contact."""
        if not self.has_wall:
            return None
        depth = float(self.wall_normal @ (p_m - self.wall_point_m))
        if depth <= 0.0:
            return None
        rate = float(self.wall_normal @ v_m_s)
        push = max(self.wall_k * depth + self.wall_c * rate, 0.0)
        return -push * self.wall_normal

    def contact(self, t_s: float, p_m: np.ndarray, v_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(person + spring + wall force, wall force) on the hand [N], each (3,) (payload weight excluded)."""
        total = np.zeros(3)
        wall = np.zeros(3)
        f = self.push(t_s)
        if f is not None:
            total += f
        f = self.spring(p_m, v_m_s)
        if f is not None:
            total += f
        f = self.wall(p_m, v_m_s)
        if f is not None:
            total += f
            wall = f
        return total, wall
