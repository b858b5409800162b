"""The state as JSON: the fields of ``GET /api/state``, of every WebSocket sample and of every MCAP ``/state``
message (pydantic models for the OpenAPI document and the recordings' schema), and the one function that turns a
loop ``Snapshot`` into them. Shared by the console and the recorder; imports neither.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from controller.collision_values import CollisionStatus
from controller.commands import replay_id
from controller.types import ControlStatus, Gains, ReplayStatus, Snapshot

Vec3Out = Annotated[list[float], Field(min_length=3, max_length=3)]


Vec3OrNull = Annotated[list[float | None], Field(min_length=3, max_length=3)]


class FaultOut(BaseModel):
    code: str
    message: str
    t_s: float


class GainsOut(BaseModel):
    stiffness_n_per_m: Vec3Out
    damping_ns_per_m: Vec3Out
    mass_kg: Vec3Out


class LoopOut(BaseModel):
    rate_hz: float
    achieved_rate_hz: float
    period_p99_ms: float
    tick_p99_ms: float
    overruns: int
    ticks: int
    #: p99 of one tick's compute time over the last second [ms], and that as a fraction of the period.
    compute_p99_ms: float
    budget_used: float


class ControlOut(BaseModel):
    held: bool
    owner: str | None


class ReplayOut(BaseModel):
    """A running replay: the taught path's id, the phase and the progress through it (0-1)."""

    id: str
    phase: Literal["approach", "path"]
    progress: float


class StabilityOut(BaseModel):
    """The stability guard: on, acting (damping raised), its damping and stiffness scales."""

    enabled: bool
    active: bool
    damping_scale: float
    stiffness_scale: float


class CollisionOut(BaseModel):
    """Whole-arm contact detection (``controller.collision``): on, watching now (drives enabled and settled), its
    reflex and sensitivity, the friction band's multiplier (margin); per joint in the arm's order the external torque
    no hand force explains and its threshold [N m]; the hand force's magnitude and its threshold [N]; the link the
    last contact was on (``link1`` .. ``linkN``, ``hand``; null: none since the last reset); retracting: the
    ``retract`` reflex is backing the set-point off."""

    enabled: bool
    armed: bool
    reaction: Literal["stop", "retract"]
    sensitivity: float
    margin: float
    residual_nm: list[float | None]
    threshold_nm: list[float | None]
    hand_n: float | None
    hand_threshold_n: float | None
    link: str | None
    retracting: bool


class StateOut(BaseModel):
    tick: int
    t_s: float | None
    backend: str
    #: "replay" while a taught path is replayed (``replay``), else the mode in force.
    mode: Literal["follow", "hold", "adapt", "push", "replay"]
    axis: Literal["x", "y", "z"]
    target_force_n: float
    enabled: bool
    stopped: bool
    faults: list[FaultOut]
    q_rad: list[float | None]
    dq_rad_s: list[float | None]
    current_a: list[float | None]
    wrench_n: Vec3OrNull
    force_detectable: bool
    ee_position_m: Vec3OrNull
    setpoint_m: Vec3OrNull
    gains: GainsOut
    loop: LoopOut
    control: ControlOut
    notes: list[str]
    #: With the cross-check on (``cross_check`` setting): the estimate from motor currents beside the sensor's
    #: (``wrench_n``), the sensor's minus it [N], and the drift alarm (they disagreed too long); else null.
    force_current_n: Vec3OrNull | None
    force_difference_n: Vec3OrNull | None
    force_drift: bool
    #: The configured payload at the hand whose weight both estimates take out [kg].
    payload_kg: float
    #: The admittance anchor x_0: the pose the set-point springs back to, base axes [m] (``wpconsole retune``).
    anchor_m: Vec3OrNull
    #: The running replay (``POST /api/teach/{id}/replay``), null otherwise.
    replay: ReplayOut | None = None
    #: The hand's signed distance to the nearest virtual fixture [m], negative inside a forbidden region; null: none.
    fixture_distance_m: float | None
    stability: StabilityOut
    #: Whole-arm contact detection's state; null from a controller that does not run it.
    collision: CollisionOut | None = None


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats replaced by their text (NaN, inf are not JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def _floats(a: Any) -> list[float | None]:
    """A JSON-safe list: non-finite values (a faulted arm's NaN) become null."""
    return [x if math.isfinite(x) else None for x in a.tolist()]


def gains_dict(g: Gains) -> dict[str, list[float]]:
    return {
        "stiffness_n_per_m": list(g.stiffness_n_per_m),
        "damping_ns_per_m": list(g.damping_ns_per_m),
        "mass_kg": list(g.mass_kg),
    }


def state_dict(snap: Snapshot, control: ControlStatus) -> dict[str, Any]:
    """The fields of ``GET /api/state`` (and of each WebSocket sample and MCAP ``/state`` message)."""
    step, arm, st = snap.step, snap.arm, snap.loop
    return {
        "tick": snap.tick,
        "t_s": snap.t_s if math.isfinite(snap.t_s) else None,
        "backend": snap.backend,
        "mode": "replay" if step.replay is not None else step.mode.mode,
        "axis": step.mode.axis,
        "target_force_n": step.mode.target_force_n,
        "enabled": snap.enabled,
        "stopped": snap.stopped,
        "faults": [{"code": f.code, "message": f.message, "t_s": f.t_s} for f in snap.faults],
        "q_rad": _floats(arm.q_rad),
        "dq_rad_s": _floats(arm.dq_rad_s),
        "current_a": _floats(arm.current_a),
        "wrench_n": _floats(step.force_n),
        "force_detectable": step.force_detectable,
        "ee_position_m": _floats(step.ee_position_m),
        "setpoint_m": _floats(step.setpoint_m),
        "gains": gains_dict(step.gains),
        "loop": {
            "rate_hz": st.rate_hz,
            "achieved_rate_hz": st.achieved_rate_hz,
            "period_p99_ms": st.period_p99_ms,
            "tick_p99_ms": st.tick_p99_ms,
            "overruns": st.overruns,
            "ticks": st.ticks,
            "compute_p99_ms": st.compute_p99_ms,
            "budget_used": st.budget_used,
        },
        "control": {"held": control.held, "owner": control.owner},
        "notes": list(step.notes),
        "force_current_n": None if step.force_current_n is None else _floats(step.force_current_n),
        "force_difference_n": None if step.force_difference_n is None else _floats(step.force_difference_n),
        "force_drift": step.force_drift,
        "payload_kg": step.payload_kg,
        "anchor_m": _floats(step.anchor_m),
        "replay": _replay_dict(step.replay),
        "fixture_distance_m": step.fixture_distance_m,
        "stability": {
            "enabled": step.stability.enabled,
            "active": step.stability.active,
            "damping_scale": step.stability.damping_scale,
            "stiffness_scale": step.stability.stiffness_scale,
        },
        "collision": _collision_dict(step.collision),
    }


def _replay_dict(r: ReplayStatus | None) -> dict[str, Any] | None:
    return None if r is None else {"id": replay_id(r.key), "phase": r.phase, "progress": r.progress}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _collision_dict(c: CollisionStatus | None) -> dict[str, Any] | None:
    if c is None:
        return None
    return {
        "enabled": c.enabled,
        "armed": c.armed,
        "reaction": c.reaction,
        "sensitivity": c.sensitivity,
        "margin": c.margin,
        "residual_nm": [_finite(float(x)) for x in c.residual_nm],
        "threshold_nm": [_finite(float(x)) for x in c.threshold_nm],
        "hand_n": _finite(c.hand_n),
        "hand_threshold_n": _finite(c.hand_threshold_n),
        "link": c.link,
        "retracting": c.retracting,
    }
