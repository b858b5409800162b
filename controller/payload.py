"""What the hand holds, from the wrist F/T sensor at several poses: its mass, centre of mass and the sensor's bias.

At rest in pose i the sensor reads, in end-effector axes, f_i = m R_i^T g + b_f and t_i = c x (m R_i^T g) + b_t
(R_i = R_base_ee, g the gravity vector, c the centre of mass in end-effector axes, b the bias). Both are linear:
(m, b_f) by least squares over the force rows, then (m c, b_t) over the torque rows. One tare at one pose
cannot tell the tool's weight from the bias (reorienting the wrist then reads as a push); several poses can:

- mass and force bias need the gravity direction to differ between poses in the sensor's axes (rank 4);
- the centre of mass needs rotations about two axes (rank 6 in the torque rows); otherwise ``com_identified``
  is False and com_m is None: the data cannot tell it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A least-squares system counts as full rank when its smallest singular value is this share of its largest.
RANK_TOL = 1e-3


@dataclass(frozen=True)
class ToolEstimate:
    """mass_kg [kg]; com_m [m] in end-effector axes (None when not identifiable); bias_force_n (3,) [N] and
    bias_torque_nm (3,) [N m] of the sensor; rms_force_n: force residual; n_poses."""

    mass_kg: float
    com_m: tuple[float, float, float] | None
    bias_force_n: tuple[float, float, float]
    bias_torque_nm: tuple[float, float, float]
    rms_force_n: float
    n_poses: int

    @property
    def com_identified(self) -> bool:
        return self.com_m is not None


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _full_rank(A: np.ndarray) -> bool:
    s = np.linalg.svd(A, compute_uv=False)
    return bool(s[-1] > RANK_TOL * s[0])


def identify_tool(
    R_base_ee: Sequence[np.ndarray], wrench_ee: Sequence[np.ndarray], gravity_m_s2: Sequence[float]
) -> ToolEstimate:
    """The tool from mean wrenches (6,) at rest in poses R (3, 3); ValueError when the poses cannot tell the
    mass from the bias (fewer than two gravity directions in the sensor's axes) or the data is not finite."""
    if len(R_base_ee) != len(wrench_ee) or len(R_base_ee) < 2:
        raise ValueError("identify_tool: need at least two poses, one wrench per pose")
    g = np.asarray(gravity_m_s2, dtype=float)
    R = np.array([np.asarray(r, dtype=float) for r in R_base_ee])
    W = np.array([np.asarray(w, dtype=float) for w in wrench_ee])
    if R.shape[1:] != (3, 3) or W.shape[1:] != (6,) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(W))):
        raise ValueError("identify_tool: rotations must be finite (3, 3), wrenches finite (6,)")
    g_ee = np.einsum("nji,j->ni", R, g)  # R_i^T g
    A = np.vstack([np.column_stack([g_ee[i], np.eye(3)]) for i in range(len(R))])
    if not _full_rank(A):
        raise ValueError("identify_tool: the poses do not turn gravity in the sensor's axes: mass and bias are one")
    x, *_ = np.linalg.lstsq(A, W[:, :3].reshape(-1), rcond=None)
    m, bf = float(x[0]), x[1:4]
    rms = float(np.sqrt(np.mean((A @ x - W[:, :3].reshape(-1)) ** 2)))
    # t_i = -(m R^T g) x c + b_t = -skew(m g_ee) c + b_t, linear in (c, b_t)
    T = np.vstack([np.column_stack([-_skew(m * g_ee[i]), np.eye(3)]) for i in range(len(R))])
    y, *_ = np.linalg.lstsq(T, W[:, 3:].reshape(-1), rcond=None)
    com = tuple(float(c) for c in y[:3]) if abs(m) > 1e-3 and _full_rank(T) else None
    return ToolEstimate(m, com, tuple(map(float, bf)), tuple(map(float, y[3:6])), rms, len(R))  # type: ignore[arg-type]


def measured_payload_kg(configured_kg: float, force_n: np.ndarray, gravity_m_s2: Sequence[float]) -> float:
    """The mass the hand holds [kg], from a force estimate at rest (3,) [N, base axes] that already takes out
    ``configured_kg``: what is left along gravity is the difference, m = m_conf + F . g / |g|^2."""
    g = np.asarray(gravity_m_s2, dtype=float)
    return float(configured_kg + (np.asarray(force_n, dtype=float) @ g) / (g @ g))


@dataclass(frozen=True)
class CurrentMass:
    """The held mass from motor currents at rest: mass_kg [kg] and uncertainty_kg [kg], the most the joints'
    static friction band can shift it (what the currents cannot see; the thesis' figure 4.14)."""

    mass_kg: float
    uncertainty_kg: float


def mass_from_currents(
    p_nm_per_kg: np.ndarray, tau_motor_nm: np.ndarray, gravity_nm: np.ndarray, band_nm: np.ndarray
) -> CurrentMass:
    """Least squares of the joints' hold torque beyond the arm's own gravity, tau_m - g(q) = m p + tau_f, for
    m; p (nq,): the payload's gravity torque per kg at the pose [N m/kg]; band_nm (nq,): |tau_f| at most.
    ValueError when no joint feels a payload at this pose."""
    p = np.asarray(p_nm_per_kg, dtype=float)
    pp = float(p @ p)
    if pp < 1e-6:
        raise ValueError("mass_from_currents: no joint feels a payload at this pose")
    m = float(p @ (np.asarray(tau_motor_nm, dtype=float) - np.asarray(gravity_nm, dtype=float))) / pp
    return CurrentMass(m, float(np.abs(p) @ np.asarray(band_nm, dtype=float)) / pp)
