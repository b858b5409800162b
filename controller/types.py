"""Frozen, validated values that cross the controller's boundary: gains, modes, requests, steps, snapshots (the
commands every front end sends the control loop, ``Command``, are ``controller.commands``).

Everything here is immutable and checked on construction: an invalid value raises ``ValueError``
naming the parameter, so nothing invalid can reach the control loop. Vectors are per translational
axis (x, y, z) in base axes.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from dataclasses import dataclass, fields, replace
from typing import Literal, get_args

import numpy as np

from controller.collision_values import CollisionStatus
from hardware.base import ArmState, Fault
from hardware.values import Vec3, check_vec3

#: Numbers per axis or per joint as the tick passes them: an array, or plain floats (the hot path's lists).
Floats = Sequence[float] | np.ndarray
#: The same, changed in place.
MutableFloats = MutableSequence[float] | np.ndarray
Mode = Literal["follow", "hold", "adapt", "push"]
Axis = Literal["x", "y", "z"]
ForceSource = Literal["sensor", "current"]
MODES: tuple[Mode, ...] = get_args(Mode)
FORCE_SOURCES: tuple[ForceSource, ...] = get_args(ForceSource)
AXES: tuple[Axis, ...] = get_args(Axis)

#: Bounds of each gain, inclusive [unit of the field]. Served by GET /api/config.
GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "mass_kg": (0.1, 100.0),
    "damping_ns_per_m": (0.0, 1.0e4),
    "stiffness_n_per_m": (0.0, 1.0e5),
}
#: Largest push target force [N] (well under the default force limit of 150 N).
MAX_TARGET_FORCE_N = 100.0


def axis_index(axis: str) -> int:
    """0, 1, 2 for 'x', 'y', 'z'; ValueError naming ``axis`` otherwise."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, got {axis!r}")
    return AXES.index(axis)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Gains:
    """Virtual mass M [kg], damping D [N s/m] and stiffness K [N/m] per axis (eq. 3.17 / 3.21).

    Bounds in ``GAIN_BOUNDS``. D is set directly (a damping ratio would make D vanish when K = 0).
    """

    mass_kg: Vec3
    damping_ns_per_m: Vec3
    stiffness_n_per_m: Vec3

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = GAIN_BOUNDS[f.name]
            object.__setattr__(self, f.name, check_vec3(f.name, getattr(self, f.name), lo, hi))

    def with_changes(self, **changes: object) -> Gains:
        """A copy with some fields replaced (validated); unknown names raise ValueError."""
        unknown = set(changes) - set(GAIN_BOUNDS)
        if unknown:
            raise ValueError(f"unknown gain parameter(s): {sorted(unknown)}")
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ModeCommand:
    """A behaviour mode. axis: the free axis of adapt, the force axis of push (ignored by follow/hold).

    target_force_n: push only; the force the hand applies on the contact along +axis [N]
    (negative pushes along -axis), |F| <= MAX_TARGET_FORCE_N.
    """

    mode: Mode
    axis: Axis = "x"
    target_force_n: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        axis_index(self.axis)
        f = float(self.target_force_n)
        if not math.isfinite(f) or abs(f) > MAX_TARGET_FORCE_N:
            raise ValueError(f"target_force_n must be finite and within +-{MAX_TARGET_FORCE_N:g} N, got {f!r}")
        object.__setattr__(self, "target_force_n", f)


@dataclass(frozen=True)
class GainsChange:
    """Some of the gains (None keeps the one in force), merged onto the gains in force at the tick that
    applies it, so two concurrent partial edits never undo each other. Bounds in ``GAIN_BOUNDS``."""

    mass_kg: Vec3 | None = None
    damping_ns_per_m: Vec3 | None = None
    stiffness_n_per_m: Vec3 | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                lo, hi = GAIN_BOUNDS[f.name]
                object.__setattr__(self, f.name, check_vec3(f.name, value, lo, hi))

    def changes(self) -> dict[str, Vec3]:
        """The fields that are set, by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def apply_to(self, gains: Gains) -> Gains:
        """``gains`` with these fields replaced."""
        changes = self.changes()
        return gains.with_changes(**changes) if changes else gains

    def then(self, later: GainsChange) -> GainsChange:
        """This change followed by ``later`` (later fields win)."""
        return replace(self, **later.changes())  # type: ignore[arg-type]


@dataclass(frozen=True)
class ControlRequest:
    """The operator's latest wishes for the controller; None leaves a part unchanged.

    A mode change loads that mode's preset gains (``controller.modes.PRESETS``) unless ``gains`` is
    given in the same request. ``gains_change`` is merged onto the resulting gains (the ones in force,
    the preset, or ``gains``). Applied bumplessly at the start of a step.
    """

    mode: ModeCommand | None = None
    gains: Gains | None = None
    gains_change: GainsChange | None = None

    def merged(self, later: ControlRequest) -> ControlRequest:
        """One request with the effect of this one followed by ``later`` (how the loop folds its inbox)."""
        mode, gains, change = self.mode, self.gains, self.gains_change
        if later.mode is not None:
            mode, gains, change = later.mode, None, None  # a mode change loads its preset unless gains come with it
        if later.gains is not None:
            gains, change = later.gains, None
        if later.gains_change is not None:
            if gains is not None:
                gains = later.gains_change.apply_to(gains)
            else:
                change = later.gains_change if change is None else change.then(later.gains_change)
        return ControlRequest(mode=mode, gains=gains, gains_change=change)


ReplayPhase = Literal["approach", "path"]


@dataclass(frozen=True)
class ReplayStatus:
    """A running replay: its path's key, the phase, and the progress through that phase (0-1)."""

    key: int
    phase: ReplayPhase
    progress: float


@dataclass(frozen=True)
class StabilityState:
    """The stability guard after a step: enabled, active (it has raised the damping: damping_scale > 1),
    damping_scale (1..``controller.stability.MAX_DAMPING_SCALE``) and stiffness_scale (its bound..1)."""

    enabled: bool = True
    active: bool = False
    damping_scale: float = 1.0
    stiffness_scale: float = 1.0


@dataclass(frozen=True)
class ControlStatus:
    """Who holds the control lock: held, and owner (a display name)."""

    held: bool
    owner: str | None = None


@dataclass(frozen=True)
class Step:
    """The result of one ``Controller.step``. Arrays are read-only.

    q_cmd_rad (nq,): joint set-points for the drives; setpoint_m (3,): admittance set-point x_d [m];
    anchor_m (3,): x_0, the pose the set-point springs back to [m]; ee_position_m (3,): measured hand
    position [m]; force_n (3,): estimated external force on the hand, base axes [N], filtered;
    force_detectable: False where the estimate is inside the friction band (current-based force:
    a small force there is unobservable, not zero); mode, gains: in force after this step;
    faults: latched controller faults (until ``Controller.reset``); notes: why a set-point was refused
    or limited in this step (workspace, IK, joint limit, speed), empty when nothing was;
    force_difference_n (3,): with ``ControllerConfig.cross_check``, the sensor's estimate minus the one from
    motor currents computed alongside [N] (None without); force_drift: the two have disagreed by more than
    ``cross_check_n`` for ``cross_check_s`` (``controller.crosscheck``); force_current_n (3,): that
    current-based estimate itself [N] (None without cross_check); payload_kg: the configured payload
    (``PayloadConfig``) whose weight both estimates take out [kg]; replay: the running replay (the state's
    mode then reads "replay"), None otherwise; fixture_distance_m: the measured hand's
    signed distance to the nearest virtual fixture [m], negative inside a forbidden region (None without
    fixtures); stability: the stability guard's state; collision: the whole-arm contact detector's state
    (``controller.collision``; None from a step that did not run it).
    """

    q_cmd_rad: np.ndarray
    setpoint_m: np.ndarray
    anchor_m: np.ndarray
    ee_position_m: np.ndarray
    force_n: np.ndarray
    force_detectable: bool
    mode: ModeCommand
    gains: Gains
    faults: tuple[Fault, ...] = ()
    notes: tuple[str, ...] = ()
    force_difference_n: np.ndarray | None = None
    force_drift: bool = False
    force_current_n: np.ndarray | None = None
    payload_kg: float = 0.0
    replay: ReplayStatus | None = None
    fixture_distance_m: float | None = None
    stability: StabilityState = StabilityState()
    collision: CollisionStatus | None = None


#: Step's field names, in order (``step_of`` must be given every one).
STEP_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Step))


def step_of(values: dict[str, object]) -> Step:
    """The ``Step`` with these field values (every field, by name: ``STEP_FIELDS``), made without the frozen
    dataclass's ``__init__`` (its 17 per-field ``object.__setattr__`` calls cost ~3 us a tick): for the controller's
    tick, whose values are its own checked state."""
    step: Step = object.__new__(Step)
    step.__dict__.update(values)
    return step


@dataclass(frozen=True)
class LoopStats:
    """Timing of the control loop. rate_hz: configured; achieved_rate_hz: measured over the last
    window; period_*_ms: tick-to-tick period; tick_p99_ms: compute time of one tick; overruns: ticks
    that took longer than one period (since start); compute_p99_ms: p99 of one tick's compute time over the
    last second; budget_used: that p99 as a fraction of the period (1.0: the loop has no time left)."""

    rate_hz: float
    achieved_rate_hz: float = 0.0
    period_mean_ms: float = 0.0
    period_p99_ms: float = 0.0
    jitter_ms: float = 0.0
    tick_p99_ms: float = 0.0
    overruns: int = 0
    ticks: int = 0
    compute_p99_ms: float = 0.0
    budget_used: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """What the loop publishes after each tick (latest value wins).

    faults: every active fault (arm, controller, loop); stopped: the stop latch (cleared by reset only).
    period_s: time since the previous tick started [s] (0 on the first); compute_s: this tick's work [s]
    (from its start to the arm's command, before the snapshot is published).
    """

    tick: int
    t_s: float
    backend: str
    arm: ArmState
    step: Step
    enabled: bool
    stopped: bool
    faults: tuple[Fault, ...]
    loop: LoopStats
    period_s: float = 0.0
    compute_s: float = 0.0
