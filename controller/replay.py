"""Compliant replay of a taught path: the admittance anchor moves along it, so a push still moves the hand
off the path (by about F/K) and it comes back (issue 12).

The path arrives in the control process as ``ReplayChunk`` commands (``CHUNK_POINTS`` points each, resampled
at ``REPLAY_RATE_HZ``) into a buffer preallocated once (``ReplayPath``: ``MAX_REPLAY_POINTS``); a
``ReplayStart`` is refused unless every chunk of that path arrived. A replay (``Replay``) has two phases:
- approach: the anchor moves from the present set-point to the path's start on a minimum-jerk profile
  (s = 10 u^3 - 15 u^4 + 6 u^5, whose peak speed is 1.875 d / T), its duration T chosen so that the peak
  speed is ``APPROACH_SPEED_M_S`` (at least ``MIN_APPROACH_S``);
- path: the anchor interpolates linearly between the points, the taught time scaled by the speed factor.
Then the replay ends (the controller holds the last point, mode hold).

``path_problem`` checks a whole path before it is sent (console side): every point inside the controller's
workspace shell and reachable by the controller's own IK within the joint limits less its margin
(``ControllerConfig``: one source), and no point faster than the set-point speed limit at that speed factor.
No allocation grows with the path inside the tick: ``Replay.advance`` writes into the anchor array.
"""

from __future__ import annotations

import math

import numpy as np

from controller import safety
from controller.commands import (
    CHUNK_POINTS,
    MAX_REPLAY_CHUNKS,
    MAX_REPLAY_POINTS,
    REPLAY_RATE_HZ,
    ReplayChunk,
    ReplayStart,
)
from controller.config import ControllerConfig
from controller.dls import dls_settings, solve_prepared
from controller.kinematics import ArmModel
from controller.modes import PRESETS
from controller.types import GAIN_BOUNDS, Gains, MutableFloats, ReplayPhase, ReplayStatus

#: Peak anchor speed of the approach phase [m/s].
APPROACH_SPEED_M_S = 0.1
#: Shortest approach [s] (a hand already at the start still ramps in).
MIN_APPROACH_S = 0.2
#: Anchor stiffness of a replay when the request names none [N/m] (a 10 N push moves the hand 1 cm).
DEFAULT_STIFFNESS_N_PER_M = 1000.0
#: Damping of a free (K = 0) replay axis [N s/m] (the follow preset's).
FREE_AXIS_DAMPING_NS_PER_M = 100.0
#: IK iterations per path point in ``path_problem`` (each point starts from the previous solution).
CHECK_IK_ITERATIONS = 50


def replay_gains(stiffness_n_per_m: tuple[float, float, float] | None) -> Gains:
    """The replay's gains: the hold preset's mass, the given stiffness (default ``DEFAULT_STIFFNESS_N_PER_M``),
    damping critical for them (D = 2 sqrt(M K), at least ``FREE_AXIS_DAMPING_NS_PER_M``)."""
    m = PRESETS["hold"].mass_kg
    k = stiffness_n_per_m if stiffness_n_per_m is not None else (DEFAULT_STIFFNESS_N_PER_M,) * 3
    d_hi = GAIN_BOUNDS["damping_ns_per_m"][1]
    d = tuple(min(d_hi, max(FREE_AXIS_DAMPING_NS_PER_M, 2.0 * math.sqrt(mi * ki))) for mi, ki in zip(m, k, strict=True))
    return Gains(m, d, k)  # type: ignore[arg-type]


class ReplayPath:
    """The loop's path buffer, preallocated for ``MAX_REPLAY_POINTS`` points (x, y, z) [m]."""

    def __init__(self) -> None:
        self.xyz_m = np.zeros((MAX_REPLAY_POINTS, 3))
        self._counts = np.zeros(MAX_REPLAY_CHUNKS, dtype=np.int64)  # points received per chunk (0: none)
        self.key = -1

    def load(self, chunk: ReplayChunk) -> None:
        """Store one chunk; a chunk of another path empties the buffer first."""
        if chunk.key != self.key:
            self.key = chunk.key
            self._counts[:] = 0
        at = chunk.index * CHUNK_POINTS
        xyz = chunk.xyz_m
        for i in range(chunk.count):
            row = self.xyz_m[at + i]
            row[0], row[1], row[2] = xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]
        self._counts[chunk.index] = chunk.count

    def problem(self, key: int, points: int) -> str | None:
        """Why the path ``key`` of ``points`` points is not complete in the buffer, or None."""
        if key != self.key:
            return f"replay refused: no chunk of path {key:08x} arrived"
        full, rest = divmod(points, CHUNK_POINTS)
        n = full + (rest > 0)
        expected = np.full(n, CHUNK_POINTS)
        if rest:
            expected[-1] = rest
        got = self._counts[:n]
        if not np.array_equal(got, expected):
            missing = int(np.count_nonzero(got != expected))
            return f"replay refused: {missing} of the path's {n} chunks missing or incomplete"
        return None


class Replay:
    """The running replay (one per controller; not thread-safe)."""

    def __init__(self) -> None:
        self.path = ReplayPath()
        self.active = False
        self.phase: ReplayPhase = "approach"
        self._key = 0
        self._n = 0
        self._speed = 1.0
        self._t = 0.0
        self._approach_s = MIN_APPROACH_S
        self._path_s = 0.0
        self._from = np.zeros(3)
        self._delta = np.zeros(3)

    def start(self, cmd: ReplayStart, from_m: np.ndarray) -> str | None:
        """Start replaying from the set-point ``from_m`` (3,) [m]; the reason when refused."""
        why = self.path.problem(cmd.key, cmd.points)
        if why is not None:
            return why
        self._key, self._n, self._speed = cmd.key, cmd.points, cmd.speed
        self._from[:] = from_m
        self._delta[:] = self.path.xyz_m[0] - from_m
        d = math.sqrt(float(self._delta @ self._delta))
        self._approach_s = max(MIN_APPROACH_S, 1.875 * d / APPROACH_SPEED_M_S)
        self._path_s = (cmd.points - 1) / REPLAY_RATE_HZ
        self._t = 0.0
        self.phase = "approach"
        self.active = True
        return None

    def cancel(self) -> None:
        self.active = False

    @property
    def last_point_m(self) -> np.ndarray:
        return self.path.xyz_m[self._n - 1]

    def advance(self, dt_s: float, anchor_m: MutableFloats) -> bool:
        """Move the anchor (3,) [m] one tick on (in place); False once the path's end is reached (then inactive)."""
        if self.phase == "approach":
            self._t += dt_s
            u = min(1.0, self._t / self._approach_s)
            s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
            start, delta = self._from.tolist(), self._delta.tolist()
            for i in range(3):
                anchor_m[i] = start[i] + s * delta[i]
            if u >= 1.0:
                self.phase, self._t = "path", 0.0
            return True
        self._t += dt_s * self._speed
        x = self._t * REPLAY_RATE_HZ
        i = int(x)
        pts = self.path.xyz_m
        if i >= self._n - 1:
            anchor_m[:] = pts[self._n - 1].tolist()
            self.active = False
            return False
        a, b, frac = pts[i].tolist(), pts[i + 1].tolist(), x - i
        for k in range(3):
            anchor_m[k] = a[k] + frac * (b[k] - a[k])
        return True

    def status(self) -> ReplayStatus | None:
        if not self.active:
            return None
        total = self._approach_s if self.phase == "approach" else self._path_s
        progress = min(1.0, self._t / total) if total > 0.0 else 1.0
        return ReplayStatus(self._key, self.phase, progress)


def path_problem(
    arm: ArmModel, config: ControllerConfig, xyz_m: np.ndarray, q_start_rad: np.ndarray, speed: float
) -> str | None:
    """Why the path (N, 3) [m] at ``REPLAY_RATE_HZ`` cannot be replayed at ``speed``, or None (see module doc).

    q_start_rad: the arm's present joints, where the IK chain starts (the approach ends at point 0)."""
    if not (2 <= len(xyz_m) <= MAX_REPLAY_POINTS):
        return f"the path has {len(xyz_m)} points: 2 to {MAX_REPLAY_POINTS} can be replayed"
    step = np.linalg.norm(np.diff(xyz_m, axis=0), axis=1)
    fastest = float(step.max()) * REPLAY_RATE_HZ * speed
    if fastest > config.max_speed_m_s:
        return (
            f"the path moves at up to {fastest:.3f} m/s at speed {speed:g}, over the set-point speed limit"
            f" {config.max_speed_m_s:g} m/s"
        )
    shoulder = np.zeros(3)
    reach = float(arm.description.max_reach_m)
    ik = dls_settings(tol_m=max(config.ik_tol_m, 1e-5), max_iterations=CHECK_IK_ITERATIONS)
    q = np.asarray(q_start_rad, dtype=float).copy()
    for i, p in enumerate(xyz_m):
        why = safety.workspace_problem(p, shoulder, reach, config.workspace_margin_m, config.min_radius_m)
        if why is not None:
            return f"point {i} of the path is unreachable: {why}"
        lo, hi = safety.ik_limits(q, arm.q_min_rad, arm.q_max_rad, config.joint_limit_margin_rad)
        r = solve_prepared(arm, p, q, ik, lo, hi)
        if not r.converged:
            where = ", ".join(f"{v:.3f}" for v in p)
            return f"point {i} of the path ({where}) m is unreachable within the joint limits: IK {r.reason}"
        q = np.asarray(r.q, dtype=float)
    return None
