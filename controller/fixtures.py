"""Virtual fixtures in the admittance law: keep-out planes and a keep-in box (``FixturesConfig``).

Every fixture is a set of half-spaces ``n . x >= c`` (a plane: one, its normal into the allowed side; the
box: six, its faces' inward normals). Inside the law, for the set-point x and its velocity v:

- ``add_force``: before the integration, each violated half-space (depth ``e = c - n . x > 0``) adds a stiff
  one-sided spring-damper along its normal, ``f = max(0, K e - D (n . v)) n`` (``STIFFNESS_N_PER_M``,
  ``DAMPING_NS_PER_M``; both capped for the explicit step against the lightest virtual mass, so it stays
  stable at any gains). The person pushing feels a wall: at 30 N the set-point rests F/K = 0.75 mm past it.
- ``block``: after the integration, the velocity component into each violated half-space is removed, so the
  set-point does not coast through the wall and does not bounce back off the spring (no chattering).
- ``gentle_exit``: from deeper than ``GENTLE_DEPTH_M`` the set-point steps out at most at ``EXIT_SPEED_M_S``.

Nothing clips the set-point after the fact: the constraint acts on the admittance state, so whatever a mode
feeds the law (follow, hold, adapt, push, a replayed anchor) meets the same wall. ``distance_m`` is the
signed distance of a point to the nearest fixture (negative inside a forbidden region; outside the box,
the deepest face's). Scalar work only per tick: plain floats, one dot product per half-space.
"""

from __future__ import annotations

import numpy as np

from controller.commands import FixturesConfig
from controller.types import Floats, MutableFloats

#: The fixture spring along its normal [N/m]: 30 N rests 0.75 mm past the wall.
STIFFNESS_N_PER_M = 40_000.0
#: Its damping along the normal [N s/m].
DAMPING_NS_PER_M = 400.0
#: The explicit spring and damper stay within these fractions of what one step of the lightest virtual
#: mass M tolerates: K dt^2 / M <= STEP_STIFFNESS, D dt / M <= STEP_DAMPING.
STEP_STIFFNESS = 0.25
STEP_DAMPING = 0.5
#: A set-point deeper than this inside a forbidden region [m] (fixtures loaded with the hand inside, or a push far
#: over 30 N released) leaves it no faster than ``EXIT_SPEED_M_S`` along the normal: pushed out gently.
GENTLE_DEPTH_M = 0.001
EXIT_SPEED_M_S = 0.02


def half_spaces(config: FixturesConfig) -> tuple[np.ndarray, np.ndarray]:
    """(normals (n, 3), offsets (n,)) with ``normals @ x >= offsets`` the allowed region."""
    normals: list[tuple[float, float, float]] = []
    offsets: list[float] = []
    for plane in config.planes:
        normals.append(plane.normal)
        offsets.append(float(np.dot(plane.normal, plane.point_m)))
    if config.box is not None:
        for i in range(3):
            e = [0.0, 0.0, 0.0]
            e[i] = 1.0
            normals.append((e[0], e[1], e[2]))
            offsets.append(config.box.min_m[i])
            normals.append((-e[0], -e[1], -e[2]))
            offsets.append(-config.box.max_m[i])
    return np.array(normals, dtype=float).reshape(-1, 3), np.array(offsets, dtype=float)


class Fixtures:
    """The half-spaces of one ``FixturesConfig`` and their spring in the law (module doc)."""

    def __init__(self, config: FixturesConfig | None = None) -> None:
        self.set(config or FixturesConfig())

    def set(self, config: FixturesConfig) -> None:
        """Replace the fixtures (not in the tick: the loop applies it between ticks)."""
        self.config = config
        self._n, self._c = half_spaces(config)
        self._rows = [tuple(float(a) for a in row) for row in self._n]
        self._planes = [(*row, float(c)) for row, c in zip(self._rows, self._c.tolist(), strict=True)]

    @property
    def empty(self) -> bool:
        return len(self._c) == 0

    def depths(self, x: Floats) -> list[float]:
        """Signed distance of ``x`` (3,) to each half-space's boundary [m], positive on the allowed side."""
        x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
        return [n0 * x0 + n1 * x1 + n2 * x2 - c for n0, n1, n2, c in self._planes]

    def distance_m(self, x: Floats) -> float | None:
        """The signed distance of ``x`` to the nearest fixture [m] (negative inside a forbidden region); None
        without fixtures. Planes count by their own distance, the box by its nearest (or deepest) face."""
        if not self._rows:
            return None
        return min(self.depths(x))

    def contains(self, x: Floats, tol_m: float = 0.0) -> bool:
        """True when ``x`` lies in the allowed region (within ``tol_m``)."""
        return self.empty or min(self.depths(x)) >= -tol_m

    def refusal(self, x: Floats) -> str | None:
        """Why these fixtures cannot be taken with the set-point at ``x``: it lies in a forbidden region."""
        if self.contains(x):
            return None
        mm = -1e3 * min(self.depths(x))
        return f"fixtures refused: the present set-point would lie {mm:.1f} mm inside a forbidden region"

    def add_force(self, x: Floats, v: Floats, min_mass_kg: float, dt_s: float, u: MutableFloats) -> None:
        """Add the fixtures' spring-damper force [N] on the set-point ``x`` moving at ``v`` to ``u`` (3,)."""
        if not self._rows:
            return
        d = self.depths(x)
        if min(d) >= 0.0:
            return
        k = min(STIFFNESS_N_PER_M, STEP_STIFFNESS * min_mass_kg / (dt_s * dt_s))
        c = min(DAMPING_NS_PER_M, STEP_DAMPING * min_mass_kg / dt_s)
        v0, v1, v2 = float(v[0]), float(v[1]), float(v[2])
        for i, depth in enumerate(d):
            if depth < 0.0:
                n0, n1, n2 = self._rows[i]
                f = -k * depth - c * (n0 * v0 + n1 * v1 + n2 * v2)
                if f > 0.0:
                    u[0] += f * n0
                    u[1] += f * n1
                    u[2] += f * n2

    def block(self, x: Floats, v: MutableFloats) -> None:
        """Remove from ``v`` (3,) [m/s], in place, its component into each half-space ``x`` violates."""
        if not self._rows:
            return
        d = self.depths(x)
        if min(d) >= 0.0:
            return
        for i, depth in enumerate(d):
            if depth < 0.0:
                n0, n1, n2 = self._rows[i]
                vn = n0 * float(v[0]) + n1 * float(v[1]) + n2 * float(v[2])
                if vn < 0.0:
                    v[0] -= vn * n0
                    v[1] -= vn * n1
                    v[2] -= vn * n2

    def gentle_exit(self, prev: Floats, x: MutableFloats, v: MutableFloats, dt_s: float) -> bool:
        """From ``prev`` deeper than ``GENTLE_DEPTH_M`` in a half-space, the new set-point ``x`` and its velocity
        ``v`` (both in place) leave it at most at ``EXIT_SPEED_M_S`` along its normal; True when ``x`` changed."""
        if not self._rows:
            return False
        d = self.depths(prev)
        if min(d) >= -GENTLE_DEPTH_M:
            return False
        changed = False
        max_step = EXIT_SPEED_M_S * dt_s
        for i, depth in enumerate(d):
            if depth < -GENTLE_DEPTH_M:
                n = self._rows[i]
                step = sum(n[k] * (float(x[k]) - float(prev[k])) for k in range(3))
                vn = n[0] * float(v[0]) + n[1] * float(v[1]) + n[2] * float(v[2])
                for k in range(3):
                    if step > max_step:
                        x[k] -= (step - max_step) * n[k]
                    if vn > EXIT_SPEED_M_S:
                        v[k] -= (vn - EXIT_SPEED_M_S) * n[k]
                changed = changed or step > max_step
        return changed
