"""The damped-least-squares iteration of ``controller.ik`` (eq. 3.15-3.16), the controller's per-tick IK.

``solve_prepared`` runs it with settings validated once (``dls_settings``) and limits the caller computed;
``controller.ik.solve_dls`` is the checked entry for everything else. The controller's case (the 3-row task of a
revolute chain, no orientation) runs compiled (``controller._chain.dls3``); ``_solve_from`` is the same iteration
in Python on numpy's SVD (every other case, and the reference tests/test_tick_kernel_controller.py compares the
compiled one with: equal to rounding).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import controller._chain as _chain
from controller.kinematics import ArmModel
from controller.types import Floats
from hardware.base import frozen_array
from hardware.values import check_float

try:  # numpy's own module, not a public API: where it is missing, ``_thin_svd`` takes the public wrapper
    from numpy.linalg import _umath_linalg  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover
    _umath_linalg = None  # type: ignore[assignment]
#: numpy's gufunc behind ``np.linalg.svd(full_matrices=False)`` (numpy >= 2 names it ``svd_s``), or None.
_SVD_GUFUNC = getattr(_umath_linalg, "svd_s", None)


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


def _thin_svd(J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.linalg.svd(J, full_matrices=False)``: the same LAPACK call through numpy's gufunc directly when this numpy
    has it (its wrapper spends ~7 us of Python dispatch on a 3x5 matrix, the decomposition ~6 us); a result that
    did not converge (NaN) goes through the wrapper again, which raises ``LinAlgError`` as before."""
    if _SVD_GUFUNC is not None and J.dtype == np.float64:
        U, s, Vt = _SVD_GUFUNC(J)
        if math.isfinite(s[0]):
            return U, s, Vt
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    return U, s, Vt


def _dls_step(J: np.ndarray, e: list[float], eps: float, lam_max: float, err_scale: float) -> list[float]:
    """Eq. 3.16 with adaptive damping: dq (n,) for the task error e (m,) and Jacobian J (m, n), by its SVD.

    lambda^2 = (1 - (sigma_min/eps)^2) lambda_max^2 * err_scale (err_scale in [0, 1]). The products with U^T
    and V run on plain floats for up to three rows, summed in the order numpy's BLAS sums them there (the
    step must not change by a bit); more rows (orientation): numpy's."""
    U, s_arr, Vt = _thin_svd(J)
    s = s_arr.tolist()
    r = len(s)
    s_min = s[r - 1]
    lam2 = (1.0 - (s_min / eps) ** 2) * lam_max * lam_max * err_scale if s_min < eps else 0.0
    w = [v / (v * v + lam2) for v in s] if lam2 > 0.0 else [1.0 / v if v > 1e-12 else 0.0 for v in s]
    m = len(e)
    if m > 3:
        dq: list[float] = (Vt.T @ (np.array(w) * (U.T @ np.array(e)))).tolist()
        return dq
    Ul, V = U.tolist(), Vt.tolist()
    if m == 3 and r == 3:  # the 3-row task (U^T e)_j = U_0j e_0 + U_1j e_1 + U_2j e_2, written out
        (u00, u01, u02), (u10, u11, u12), (u20, u21, u22) = Ul
        e0, e1, e2 = e
        y0 = w[0] * (u00 * e0 + u10 * e1 + u20 * e2)
        y1 = w[1] * (u01 * e0 + u11 * e1 + u21 * e2)
        y2 = w[2] * (u02 * e0 + u12 * e1 + u22 * e2)
        return [a * y0 + b * y1 + c * y2 for a, b, c in zip(V[0], V[1], V[2], strict=True)]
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

    @functools.cached_property
    def packed(self) -> tuple[float, int, float, float, float, float, float]:
        """The settings in ``controller._chain.dls3``'s order."""
        return (self.tol, self.max_iterations, self.eps, self.lam_max, self.damping_error_m, self.max_step,
                self.max_err)  # fmt: skip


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
    orientation: tuple[np.ndarray, float] | None = None,
) -> IKResult:
    """DLS from q_start with pre-validated settings and limits lo, hi (nq,) (finite values of the right shapes are
    the caller's duty): the hot-path form of ``controller.ik.solve_dls``. start_kinematics: (position (3,),
    J (6, nq)) already computed at q_start (within lo..hi), saving one FK + J pass; orientation: (R_target (3, 3),
    weight [m/rad]) adds the weighted orientation rows.

    The 3-row task (x, y, z) without orientation of an arm with a compiled chain (module doc) runs compiled."""
    if orientation is None and arm.task_rows == (0, 1, 2) and arm.chain is not None:
        return _solve_compiled(arm, target, q_start, settings, lo, hi, start_kinematics)
    return _solve_from(arm, target, q_start, settings, lo, hi, start_kinematics, orientation)


def _solve_compiled(
    arm: ArmModel, target: Floats, q_start: np.ndarray, cfg: DlsSettings, lo: list[float], hi: list[float],
    start_kinematics: tuple[np.ndarray, np.ndarray] | None,
) -> IKResult:  # fmt: skip
    """``_solve_from`` for the 3-row task without orientation, by ``controller._chain.dls3`` on the arm's chain."""
    sp, sJ = (None, None) if start_kinematics is None else start_kinematics
    q, p, status, res, it = _chain.dls3(arm.chain, target, q_start, lo, hi, cfg.packed, sp, sJ)
    reason = "converged" if status == 0 else failure_reason(status, res)
    return IKResult(frozen_array(q), status == 0, res, it, reason, frozen_array(p))


def failure_reason(status: int, residual_m: float) -> str:
    """``IKResult.reason`` of a compiled iteration that did not converge (status 1: out of iterations, 2: stalled)."""
    why = "max_iterations" if status == 1 else "stalled: out of reach or blocked by a joint limit"
    return f"{why} (residual {residual_m:.3g} m)"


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
    m = len(rows)
    sel: slice | list[int] = slice(0, m) if rows == (0, 1, 2)[:m] else list(rows)
    q = [a if a > v else v for v, a in zip(q_start.tolist(), lo, strict=True)]  # np.clip(q_start, lo, hi)
    q = [b if b < v else v for v, b in zip(q, hi, strict=True)]
    q_arr = np.array(q)
    goal = target.tolist() if isinstance(target, np.ndarray) else target
    g0, g1, g2 = goal
    xyz = m == 3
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
        if xyz:
            e0, e1, e2 = g0 - p[0], g1 - p[1], g2 - p[2]
            e = [e0, e1, e2]
            res = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        else:
            e = [goal[i] - p[i] for i in rows]
            sq = e[0] * e[0]
            for v in e[1:]:  # summed as numpy's dot sums it (not sum(), compensated from Python 3.12 on)
                sq += v * v
            res = math.sqrt(sq)
        J = J6[sel]
        ori_ok = True
        e_norm = res
        if orientation is not None:
            R_target, w_ori = orientation
            e_ori = pin.log3(R_target @ arm.ee_rotation.T)
            ori_ok = float(np.linalg.norm(e_ori)) * w_ori < cfg.tol
            e += (w_ori * e_ori).tolist()
            J = np.vstack([J, w_ori * J6[3:]])
            e_norm = math.sqrt(float(np.array(e) @ np.array(e)))
        if res < cfg.tol and ori_ok:
            return IKResult(_read_only(q_arr), True, res, it, "converged", _read_only(p_arr))
        if it >= cfg.max_iterations:
            return IKResult(_read_only(q_arr), False, res, it, failure_reason(1, res), frozen_array(p))
        no_progress = no_progress + 1 if res > best_res * (1.0 - 1e-9) else 0
        best_res = res if res < best_res else best_res
        if no_progress >= 5:
            reason = failure_reason(2, res)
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
    q_new = [a + b for a, b in zip(q, dq, strict=True)]
    out = [v < a or v > b for v, a, b in zip(q_new, lo, hi, strict=True)]
    if True not in out:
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
    peak = max(max(dq), -min(dq))
    if peak > max_step:
        f = max_step / peak
        dq = [v * f for v in dq]
    return dq
