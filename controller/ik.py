"""Inverse kinematics: geometric for the planar 2-link arm (eq. 3.5-3.14), damped least squares (eq. 3.15-3.16).

``solve_dls`` iterates dq = sum_i sigma_i / (sigma_i^2 + lambda^2) v_i u_i^T e (eq. 3.16, the SVD of the
task Jacobian) with the damping adapted from the smallest singular value (Maciejewski and Klein; Buss and
Kim 2004, section 5): lambda^2 = (1 - (sigma_min/eps)^2) lambda_max^2 when sigma_min < eps, else 0. Far from
singularities it is the plain pseudo-inverse (Gauss-Newton, quadratic convergence); near full stretch or
a folded arm the damping bounds the joint step. The task error is clamped per iteration (Buss' clamping)
and the step is scaled to at most ``max_step_rad``. Joint limits: a joint whose step would cross a limit
is clamped there and locked for the rest of the iteration, and the step is re-solved for the others.
Only the arm's task axes are used (the planar SimPartner has no z row).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from controller.dls import IKResult, dls_settings, solve_prepared
from controller.kinematics import ArmModel
from hardware.base import frozen_array
from hardware.values import check_float


@dataclass(frozen=True)
class TwoLinkResult:
    """q (2,) [rad] (shoulder, elbow); reachable: False when the target is outside the annulus
    |l1 - l2| <= r <= l1 + l2 (then q is the closest pose, pointing at the target); reason."""

    q: np.ndarray
    reachable: bool
    reason: str


def _check_vec(name: str, value: object, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def solve_two_link(
    target_xy_m: object, l1_m: float, l2_m: float, elbow: Literal["up", "down"] = "down"
) -> TwoLinkResult:
    """Geometric IK of the planar 2-link arm (eq. 3.5-3.14) in its plane (x, y) [m].

    c2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2), s2 = +-sqrt(1 - c2^2), q2 = atan2(s2, c2),
    q1 = atan2(y, x) - atan2(l2 s2, l1 + l2 c2). elbow='down' takes s2 >= 0 (q2 >= 0: with the target
    to the right the elbow is below the shoulder-hand line, SimPartner's home), 'up' s2 <= 0.
    """
    xy = _check_vec("target_xy_m", target_xy_m, 2)
    l1 = check_float("l1_m", l1_m, 1e-6, 1e3)
    l2 = check_float("l2_m", l2_m, 1e-6, 1e3)
    if elbow not in ("up", "down"):
        raise ValueError(f"elbow must be 'up' or 'down', got {elbow!r}")
    x, y = float(xy[0]), float(xy[1])
    r2 = x * x + y * y
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    reachable = -1.0 - 1e-12 <= c2 <= 1.0 + 1e-12
    reason = "reachable"
    if not reachable:
        r = math.sqrt(r2)
        reason = f"unreachable: |target| = {r:.6g} m outside [{abs(l1 - l2):.6g}, {l1 + l2:.6g}] m"
    c2 = min(1.0, max(-1.0, c2))
    s2 = math.sqrt(max(0.0, 1.0 - c2 * c2)) * (1.0 if elbow == "down" else -1.0)
    q2 = math.atan2(s2, c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * c2)
    q1 = math.atan2(math.sin(q1), math.cos(q1))
    return TwoLinkResult(frozen_array((q1, q2)), reachable, reason)


def solve_dls(
    arm: ArmModel,
    target_m: object,
    q0: object,
    *,
    tol_m: float = 1e-6,
    max_iterations: int = 200,
    sigma_threshold: float = 0.04,
    damping_max: float = 0.04,
    damping_error_m: float = 1e-3,
    max_step_rad: float = 0.2,
    max_error_m: float = 0.1,
    max_motion_rad: float = math.inf,
    restarts: int = 0,
    q_min_rad: np.ndarray | None = None,
    q_max_rad: np.ndarray | None = None,
    orientation_target: np.ndarray | None = None,
    orientation_weight_m_per_rad: float = 0.0,
) -> IKResult:
    """Damped least squares IK of the hand position (task axes) from the warm start q0 (nq,).

    target_m (3,) [m], base axes. tol_m: position tolerance. sigma_threshold [m/rad] (eps) and
    damping_max [m/rad] (lambda_max): adaptive damping, scaled down by (residual/damping_error_m)^2
    once the residual is under damping_error_m [m] so that the last iterations converge fast (the
    damping bounds the big first steps near a singularity). max_step_rad: largest joint change per
    iteration (inf-norm). max_error_m: task error clamp per iteration. max_motion_rad: bound on
    |q - q0| (inf-norm) of the result (a controller passes joint speed * dt). restarts: when q0 does
    not converge, retry from that many deterministic other starts (mid-range, then seeded random
    poses within the limits); the best result is returned. q_min_rad / q_max_rad (nq,): limits
    (default the arm's). orientation_target (3, 3) R_base_ee with orientation_weight_m_per_rad > 0
    adds the weighted orientation error (log map) as three more rows; convergence then also needs the
    orientation error times the weight under tol_m.
    """
    target = _check_vec("target_m", target_m, 3)
    q_start = _check_vec("q0", q0, arm.nq)
    if not isinstance(restarts, int) or not 0 <= restarts <= 100:
        raise ValueError(f"restarts must be an int in [0, 100], got {restarts!r}")
    lo = arm.q_min_rad if q_min_rad is None else _check_vec("q_min_rad", q_min_rad, arm.nq)
    hi = arm.q_max_rad if q_max_rad is None else _check_vec("q_max_rad", q_max_rad, arm.nq)
    if np.any(lo > hi):
        raise ValueError("q_min_rad must not exceed q_max_rad")
    motion = float(max_motion_rad)
    if not motion > 0.0:
        raise ValueError(f"max_motion_rad must be > 0, got {max_motion_rad!r}")
    if math.isfinite(motion):
        lo = np.maximum(lo, np.minimum(q_start, hi) - motion)
        hi = np.minimum(hi, np.maximum(q_start, lo) + motion)
    w_ori = check_float("orientation_weight_m_per_rad", orientation_weight_m_per_rad, 0.0, 100.0)
    R_target = None
    if orientation_target is not None and w_ori > 0.0:
        R_target = np.asarray(orientation_target, dtype=float)
        if R_target.shape != (3, 3) or not np.all(np.isfinite(R_target)):
            raise ValueError("orientation_target must be a finite (3, 3) rotation")
    cfg = dls_settings(
        tol_m=tol_m, max_iterations=max_iterations, sigma_threshold=sigma_threshold, damping_max=damping_max,
        damping_error_m=damping_error_m, max_step_rad=max_step_rad, max_error_m=max_error_m,
    )  # fmt: skip
    orientation = None if R_target is None else (R_target, w_ori)
    best = solve_prepared(arm, target, q_start, cfg, lo.tolist(), hi.tolist(), None, orientation)
    if best.converged or restarts == 0:
        return best
    rng = np.random.default_rng(12345)
    for k in range(restarts):
        start = (lo + hi) / 2.0 if k == 0 else rng.uniform(lo, hi)
        r = solve_prepared(arm, target, start, cfg, lo.tolist(), hi.tolist(), None, orientation)
        if r.residual_m < best.residual_m:
            best = r
        if best.converged:
            break
    return best
