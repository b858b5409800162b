"""Guards of one tick: finite state, workspace, joint-limit margin, joint speed, force limit (thesis 4.2.5).

Each check returns None when fine, or the reason as text (the controller reports it in ``Step.notes``
or latches it as a ``Fault``). Pure functions on arrays; nothing here allocates much.
"""

from __future__ import annotations

import math

import numpy as np

from hardware.base import ArmState


def state_problem(state: ArmState, nq: int, need_wrench: bool) -> str | None:
    """Why ``state`` cannot be used (wrong shape, NaN/inf in q, dq, current or wrench), or None."""
    for name in ("q_rad", "dq_rad_s", "current_a"):
        a = getattr(state, name)
        if a is None or np.shape(a) != (nq,):
            return f"{name} has shape {np.shape(a)}, expected ({nq},)"
        if not math.isfinite(float(a @ a)):  # NaN/inf propagate through the dot product
            return f"non-finite {name}: {np.asarray(a)}"
    w = state.wrench
    if w is not None:
        if np.shape(w) != (6,):
            return f"wrench has shape {np.shape(w)}, expected (6,)"
        if not math.isfinite(float(w @ w)):
            return f"non-finite wrench: {np.asarray(w)}"
    elif need_wrench:
        return "force_source is 'sensor' but the arm reports no wrench"
    if not math.isfinite(state.t_s):
        return f"non-finite t_s: {state.t_s}"
    return None


def workspace_problem(
    p_m: np.ndarray, shoulder_m: np.ndarray, reach_m: float, margin_m: float, min_radius_m: float
) -> str | None:
    """Why the set-point p_m (3,) is outside the reachable shell around the shoulder, or None."""
    d = p_m - shoulder_m
    r = math.sqrt(float(d @ d))
    if r > reach_m - margin_m:
        return f"set-point {r:.4f} m from the shoulder, beyond reach {reach_m:.3f} m - margin {margin_m:.3f} m"
    if r < min_radius_m:
        return f"set-point {r:.4f} m from the shoulder, inside the folded-arm radius {min_radius_m:.3f} m"
    return None


def ik_limits(
    q_ref: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, margin_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """Joint bounds for IK: the limits shrunk by the margin, widened to include q_ref (nq,) so that an
    arm already inside the margin may stay there (but not go further in)."""
    lo = np.minimum(q_min + margin_rad, q_ref)
    hi = np.maximum(q_max - margin_rad, q_ref)
    return lo, hi


def limit_joint_step(q_prev: np.ndarray, q_new: np.ndarray, max_step_rad: np.ndarray) -> tuple[np.ndarray, float]:
    """q_new with the step from q_prev scaled (direction kept) so that every joint's change is within
    max_step_rad (nq,); returns (q, scale in (0, 1], 1 when not limited)."""
    dq = q_new - q_prev
    ratio = float(np.max(np.abs(dq) / max_step_rad))
    if ratio <= 1.0:
        return q_new, 1.0
    return q_prev + dq / ratio, 1.0 / ratio


def joint_limit_problem(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, tol_rad: float) -> str | None:
    """Which joint is beyond its hard limit by more than tol_rad, or None."""
    bad = np.flatnonzero((q < q_min - tol_rad) | (q > q_max + tol_rad))
    if bad.size == 0:
        return None
    i = int(bad[0])
    return f"joint {i} at {q[i]:.4f} rad outside its limits [{q_min[i]:.4f}, {q_max[i]:.4f}] rad"


def deadband(force_n: np.ndarray, deadband_n: float, out: np.ndarray) -> np.ndarray:
    """Soft deadband on the force magnitude (direction kept, continuous): F (1 - db/|F|)+ into ``out``."""
    mag = math.sqrt(float(force_n @ force_n))
    if mag <= deadband_n:
        out[:] = 0.0
    else:
        np.multiply(force_n, 1.0 - deadband_n / mag, out=out)
    return out
