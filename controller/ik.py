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

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from controller.kinematics import ArmModel
from controller.types import Floats
from hardware.base import frozen_array
from hardware.values import check_float


@dataclass(frozen=True)
class IKResult:
    """q (nq,) [rad]: the solution (best effort when not converged); converged: residual under the
    tolerance; residual_m: |target - position(q)| on the task axes [m]; iterations: joint updates made;
    reason: 'converged', 'max_iterations', 'stalled' (no progress: out of reach or blocked by a
    limit), with the residual; position_m (3,): hand position at q [m]."""

    q: np.ndarray
    converged: bool
    residual_m: float
    iterations: int
    reason: str
    position_m: np.ndarray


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


def _dls_step(J: np.ndarray, e: list[float], eps: float, lam_max: float, err_scale: float) -> list[float]:
    """Eq. 3.16 with adaptive damping: dq (n,) for the task error e (m,) and Jacobian J (m, n), by its SVD.

    lambda^2 = (1 - (sigma_min/eps)^2) lambda_max^2 * err_scale (err_scale in [0, 1]). The products with U^T
    and V run on plain floats for up to three rows, summed in the order numpy's BLAS sums them there (the
    step must not change by a bit); more rows (orientation): numpy's."""
    U, s_arr, Vt = np.linalg.svd(J, full_matrices=False)
    s = s_arr.tolist()
    r = len(s)
    s_min = s[r - 1]
    lam2 = (1.0 - (s_min / eps) ** 2) * lam_max * lam_max * err_scale if s_min < eps else 0.0
    w = [0.0] * r
    for j in range(r):
        v = s[j]
        w[j] = v / (v * v + lam2) if lam2 > 0.0 else 1.0 / v if v > 1e-12 else 0.0
    m = len(e)
    if m > 3:
        dq: list[float] = (Vt.T @ (np.array(w) * (U.T @ np.array(e)))).tolist()
        return dq
    Ul, V = U.tolist(), Vt.tolist()
    y = [0.0] * r
    for j in range(r):  # (U^T e)_j = sum_i U_ij e_i
        t = Ul[0][j] * e[0]
        for i in range(1, m):
            t += Ul[i][j] * e[i]
        y[j] = w[j] * t
    n = len(V[0])
    out = [0.0] * n
    for k in range(n):  # dq_k = sum_j V_kj y_j
        t = V[0][k] * y[0]
        for j in range(1, r):
            t += V[j][k] * y[j]
        out[k] = t
    return out


@dataclass(frozen=True)
class DlsSettings:
    """Validated settings of the DLS iteration (``dls_settings``); see ``solve_dls`` for their meaning."""

    tol: float
    max_iterations: int
    eps: float
    lam_max: float
    damping_error_m: float
    max_step: float
    max_err: float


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
    best = _solve_from(arm, target, q_start, cfg, lo.tolist(), hi.tolist(), None, orientation)
    if best.converged or restarts == 0:
        return best
    rng = np.random.default_rng(12345)
    for k in range(restarts):
        start = (lo + hi) / 2.0 if k == 0 else rng.uniform(lo, hi)
        r = _solve_from(arm, target, start, cfg, lo.tolist(), hi.tolist(), None, orientation)
        if r.residual_m < best.residual_m:
            best = r
        if best.converged:
            break
    return best


@functools.lru_cache(maxsize=32)
def dls_settings(
    *,
    tol_m: float = 1e-6,
    max_iterations: int = 200,
    sigma_threshold: float = 0.04,
    damping_max: float = 0.04,
    damping_error_m: float = 1e-3,
    max_step_rad: float = 0.2,
    max_error_m: float = 0.1,
) -> DlsSettings:
    """Validated DLS settings for ``solve_prepared`` (the controller's per-tick call, no re-validation); the same
    arguments give the same (frozen) value."""
    if not isinstance(max_iterations, int) or not 0 <= max_iterations <= 100000:
        raise ValueError(f"max_iterations must be an int in [0, 100000], got {max_iterations!r}")
    return DlsSettings(
        tol=check_float("tol_m", tol_m, 1e-12, 1.0),
        max_iterations=max_iterations,
        eps=check_float("sigma_threshold", sigma_threshold, 0.0, 10.0),
        lam_max=check_float("damping_max", damping_max, 0.0, 10.0),
        damping_error_m=check_float("damping_error_m", damping_error_m, 1e-9, 10.0),
        max_step=check_float("max_step_rad", max_step_rad, 1e-6, 10.0),
        max_err=check_float("max_error_m", max_error_m, 1e-6, 100.0),
    )


def solve_prepared(
    arm: ArmModel,
    target: Floats,
    q_start: np.ndarray,
    settings: DlsSettings,
    lo: list[float],
    hi: list[float],
    start_kinematics: tuple[np.ndarray, np.ndarray] | None = None,
) -> IKResult:
    """Position-only DLS from q_start with pre-validated settings and limits lo, hi (nq,) (finite values of the
    right shapes are the caller's duty): the hot-path form of ``solve_dls``. start_kinematics: (position (3,),
    J (6, nq)) already computed at q_start (within lo..hi), saving one FK + J pass."""
    return _solve_from(arm, target, q_start, settings, lo, hi, start_kinematics, None)


def _solve_from(
    arm: ArmModel,
    target: Floats,
    q_start: np.ndarray,
    cfg: DlsSettings,
    lo: list[float],
    hi: list[float],
    start_kinematics: tuple[np.ndarray, np.ndarray] | None,
    orientation: tuple[np.ndarray, float] | None,
) -> IKResult:
    """The DLS iteration, on plain floats but for pinocchio's and the SVD's arrays."""
    rows = arm.task_rows
    m, n = len(rows), arm.nq
    sel: slice | list[int] = slice(0, m) if rows == (0, 1, 2)[:m] else list(rows)
    q = q_start.tolist()
    for k in range(n):  # np.clip(q_start, lo, hi)
        v, a, b = q[k], lo[k], hi[k]
        v = a if a > v else v
        q[k] = b if b < v else v
    q_arr = np.array(q)
    goal = target.tolist() if isinstance(target, np.ndarray) else target
    best_res = math.inf
    no_progress = 0
    it = 0
    while True:
        if start_kinematics is not None:
            p_arr, J6 = start_kinematics
            start_kinematics = None
        else:
            p_arr, J6 = arm.position_and_jacobian(q_arr)
        p = p_arr.tolist()
        e = [0.0] * m
        sq = 0.0
        for j in range(m):
            d = e[j] = goal[rows[j]] - p[rows[j]]
            sq = d * d if j == 0 else sq + d * d
        res = math.sqrt(sq)
        J = J6[sel]
        ori_ok = True
        e_norm = res
        if orientation is not None:
            R_target, w_ori = orientation
            e_ori = pin.log3(R_target @ arm.ee_placement.rotation.T)
            ori_ok = float(np.linalg.norm(e_ori)) * w_ori < cfg.tol
            e += (w_ori * e_ori).tolist()
            J = np.vstack([J, w_ori * J6[3:]])
            e_norm = math.sqrt(float(np.array(e) @ np.array(e)))
        if res < cfg.tol and ori_ok:
            return IKResult(_read_only(q_arr), True, res, it, "converged", _read_only(p_arr))
        if it >= cfg.max_iterations:
            return IKResult(
                _read_only(q_arr), False, res, it, f"max_iterations (residual {res:.3g} m)", frozen_array(p)
            )
        no_progress = no_progress + 1 if res > best_res * (1.0 - 1e-9) else 0
        best_res = res if res < best_res else best_res
        if no_progress >= 5:
            reason = f"stalled: out of reach or blocked by a joint limit (residual {res:.3g} m)"
            return IKResult(_read_only(q_arr), False, res, it, reason, frozen_array(p))
        if e_norm > cfg.max_err:
            f = cfg.max_err / e_norm
            for j in range(len(e)):
                e[j] *= f
        scale = (res / cfg.damping_error_m) ** 2
        scale = 1.0 if scale > 1.0 else scale
        dq = _dls_step(J, e, cfg.eps, cfg.lam_max, scale)
        q = _limited_update(q, dq, J, e, cfg, scale, lo, hi)
        q_arr = np.array(q)
        it += 1


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _limited_update(
    q: list[float],
    dq: list[float],
    J: np.ndarray,
    e: list[float],
    cfg: DlsSettings,
    scale: float,
    lo: list[float],
    hi: list[float],
) -> list[float]:
    """q + dq with the step scaled to max_step and joints that would cross a limit locked there."""
    n = len(q)
    dq = _cap_step(dq, cfg.max_step)
    q_new = [0.0] * n
    out = [False] * n
    locked = False
    for k in range(n):
        v = q_new[k] = q[k] + dq[k]
        if v < lo[k] or v > hi[k]:
            out[k] = locked = True
    if not locked:
        return q_new
    dq_lock = [0.0] * n
    for k in range(n):
        if out[k]:
            v = q_new[k]
            v = lo[k] if lo[k] > v else v
            dq_lock[k] = (hi[k] if hi[k] < v else v) - q[k]
    J_free = J.copy()
    J_free[:, out] = 0.0
    Jd = (J @ np.array(dq_lock)).tolist()
    e_free = [e[i] - Jd[i] for i in range(len(e))]
    dq_free = _cap_step(_dls_step(J_free, e_free, cfg.eps, cfg.lam_max, scale), cfg.max_step)
    for k in range(n):
        v = q[k] + (dq_lock[k] if out[k] else dq_free[k])
        v = lo[k] if lo[k] > v else v
        q_new[k] = hi[k] if hi[k] < v else v
    return q_new


def _cap_step(dq: list[float], max_step: float) -> list[float]:
    """dq scaled down so that its largest joint change is max_step (inf-norm), when it is over."""
    peak = 0.0
    for v in dq:
        v = v if v >= 0.0 else -v
        peak = v if v > peak else peak
    if peak > max_step:
        f = max_step / peak
        dq = [v * f for v in dq]
    return dq
