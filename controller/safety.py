"""Guards of one tick: finite state, workspace, joint-limit margin, joint speed, force limit (thesis 4.2.5).

Each check returns None when fine, or the reason as text (the controller reports it in ``Step.notes``
or latches it as a ``Fault``). Pure functions on arrays; nothing here allocates much.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

import controller._chain as _chain
from controller.types import Floats, MutableFloats
from hardware.base import ArmState

_Out = TypeVar("_Out", bound=MutableFloats)


def state_problem(state: ArmState, nq: int, need_wrench: bool) -> str | None:
    """Why ``state`` cannot be used (wrong shape, NaN/inf in q, dq, current or wrench), or None. A usable state
    costs one compiled pass (``controller._chain.state_usable``: each array's shape, dtype and a @ a, t_s); the
    reason is sought only when that fails."""
    q, dq, cur, w = state.q_rad, state.dq_rad_s, state.current_a, state.wrench
    if (
        isinstance(q, np.ndarray)
        and isinstance(dq, np.ndarray)
        and isinstance(cur, np.ndarray)
        and (isinstance(w, np.ndarray) or (w is None and not need_wrench))
        and _chain.state_usable(q, dq, cur, w, nq, state.t_s)
    ):
        return None
    why = (
        _array_problem("q_rad", state.q_rad, nq)
        or _array_problem("dq_rad_s", state.dq_rad_s, nq)
        or _array_problem("current_a", state.current_a, nq)
    )
    if why is not None:
        return why
    w = state.wrench
    if w is not None:
        why = _array_problem("wrench", w, 6)
        if why is not None:
            return why
    elif need_wrench:
        return "force_source is 'sensor' but the arm reports no wrench"
    if not math.isfinite(state.t_s):
        return f"non-finite t_s: {state.t_s}"
    return None


def _array_problem(name: str, a: np.ndarray | None, n: int) -> str | None:
    shape = a.shape if isinstance(a, np.ndarray) else ()  # None: no shape
    if a is None or shape != (n,):
        return f"{name} has shape {shape}, expected ({n},)"
    if not math.isfinite(a @ a):  # NaN/inf propagate through the dot product
        return f"non-finite {name}: {np.asarray(a)}"
    return None


def workspace_problem(
    p_m: Floats, shoulder_m: Floats, reach_m: float, margin_m: float, min_radius_m: float
) -> str | None:
    """Why the set-point p_m (3,) is outside the reachable shell around the shoulder, or None."""
    d0, d1, d2 = p_m[0] - shoulder_m[0], p_m[1] - shoulder_m[1], p_m[2] - shoulder_m[2]
    r = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if r > reach_m - margin_m:
        return f"set-point {r:.4f} m from the shoulder, beyond reach {reach_m:.3f} m - margin {margin_m:.3f} m"
    if r < min_radius_m:
        return f"set-point {r:.4f} m from the shoulder, inside the folded-arm radius {min_radius_m:.3f} m"
    return None


def ik_limits(q_ref: Floats, q_min: Floats, q_max: Floats, margin_rad: float) -> tuple[list[float], list[float]]:
    """Joint bounds for IK (lo, hi) (nq,): the limits shrunk by the margin, widened to include q_ref (nq,) so
    that an arm already inside the margin may stay there (but not go further in)."""
    lo = [r if r < a + margin_rad else a + margin_rad for r, a in zip(q_ref, q_min, strict=True)]
    hi = [r if r > b - margin_rad else b - margin_rad for r, b in zip(q_ref, q_max, strict=True)]
    return lo, hi


def limit_joint_step(q_prev: Floats, q_new: Floats, max_step_rad: Floats) -> tuple[list[float], float]:
    """q_new with the step from q_prev scaled (direction kept) so that every joint's change is within
    max_step_rad (nq,); returns (q (nq,), scale in (0, 1], 1 when not limited)."""
    dq = [b - a for a, b in zip(q_prev, q_new, strict=True)]
    ratio = -math.inf
    for d, m in zip(dq, max_step_rad, strict=True):
        r = (d if d >= 0.0 else -d) / m
        ratio = r if r > ratio else ratio
    if ratio <= 1.0:
        return list(q_new), 1.0
    return [a + d / ratio for a, d in zip(q_prev, dq, strict=True)], 1.0 / ratio


def joint_limit_problem(q: Floats, q_min: Floats, q_max: Floats, tol_rad: float) -> str | None:
    """Which joint is beyond its hard limit by more than tol_rad, or None."""
    for i, (v, a, b) in enumerate(zip(q, q_min, q_max, strict=True)):
        if v < a - tol_rad or v > b + tol_rad:
            return f"joint {i} at {v:.4f} rad outside its limits [{a:.4f}, {b:.4f}] rad"
    return None


def deadband(force_n: Floats, deadband_n: float, out: _Out) -> _Out:
    """Soft deadband on the force magnitude (direction kept, continuous): F (1 - db/|F|)+ into ``out`` (3,)."""
    f0, f1, f2 = force_n[0], force_n[1], force_n[2]
    mag = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if mag <= deadband_n:
        out[0] = out[1] = out[2] = 0.0
    else:
        k = 1.0 - deadband_n / mag
        out[0], out[1], out[2] = f0 * k, f1 * k, f2 * k
    return out
