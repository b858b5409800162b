"""Frozen, validated values that cross the controller's boundary: gains, modes, requests, steps, snapshots,
and the commands every front end sends the control loop (``Command``).

Everything here is immutable and checked on construction: an invalid value raises ``ValueError``
naming the parameter, so nothing invalid can reach the control loop. Vectors are per translational
axis (x, y, z) in base axes. The loop answers a command it cannot carry out in its current state with
``CommandRefused`` (its reason in ``args[0]``); the server maps that to 409.
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence, Sequence
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from hardware.base import ArmState, Fault
from hardware.values import Vec3, check_vec3
from hardware.world import MAX_PAYLOAD_KG, MAX_POSITION_M, WorldCommand

#: Numbers per axis or per joint as the tick passes them: an array, or plain floats (the hot path's lists).
Floats = Sequence[float] | np.ndarray
#: The same, changed in place.
MutableFloats = MutableSequence[float] | np.ndarray
Mode = Literal["follow", "hold", "adapt", "push"]
Axis = Literal["x", "y", "z"]
ForceSource = Literal["sensor", "current"]
ArmAction = Literal["enable", "disable", "stop", "reset"]
MODES: tuple[Mode, ...] = get_args(Mode)
FORCE_SOURCES: tuple[ForceSource, ...] = get_args(ForceSource)
AXES: tuple[Axis, ...] = get_args(Axis)
ARM_ACTIONS: tuple[ArmAction, ...] = get_args(ArmAction)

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


@dataclass(frozen=True)
class ArmCommand:
    """enable, disable, stop (latched), reset (clears faults and the stop latch, never enables)."""

    action: ArmAction

    def __post_init__(self) -> None:
        if self.action not in ARM_ACTIONS:
            raise ValueError(f"action must be one of {ARM_ACTIONS}, got {self.action!r}")


@dataclass(frozen=True)
class PayloadConfig:
    """The mass the hand holds [kg] (0 = none), a point mass at the end-effector origin: both force estimates
    take its weight out, and enable is refused while the wrist sensor measures a mass more than
    ``ControllerConfig.payload_tolerance_kg`` from it (``Controller.payload_problem``)."""

    mass_kg: float = 0.0

    def __post_init__(self) -> None:
        m = float(self.mass_kg)
        if not (math.isfinite(m) and 0.0 <= m <= MAX_PAYLOAD_KG):
            raise ValueError(f"mass_kg must be finite and within [0, {MAX_PAYLOAD_KG:g}] kg, got {self.mass_kg!r}")
        object.__setattr__(self, "mass_kg", m)


@dataclass(frozen=True)
class SensorRebias:
    """Re-tare the wrist F/T sensor at the present pose (the hand held as it is now). reanchor: the admittance
    re-anchors at the present set-point so that the tare does not move it (off only to show the jump)."""

    reanchor: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.reanchor, bool):
            raise ValueError(f"reanchor must be a bool, got {self.reanchor!r}")


# --- teach and replay (controller.replay) --------------------------------------------------------------
#: A taught path crosses to the loop resampled at this rate [Hz]; the anchor interpolates between points.
REPLAY_RATE_HZ = 50.0
#: Longest path the loop's preallocated buffer holds: 60 s at REPLAY_RATE_HZ [points].
MAX_REPLAY_POINTS = 3001
#: Points (x, y, z) per ReplayChunk: 3 header numbers + 45 fill one 48-number command sample.
CHUNK_POINTS = 15
MAX_REPLAY_CHUNKS = -(-MAX_REPLAY_POINTS // CHUNK_POINTS)
#: The replay speed factor (1 = as taught), inclusive.
REPLAY_SPEED_BOUNDS = (0.1, 2.0)
#: Path keys are 32-bit numbers; the path's id is the key as 8 lowercase hex digits (``replay_id``).
MAX_REPLAY_KEY = 2**32 - 1
ReplayPhase = Literal["approach", "path"]
if TYPE_CHECKING:
    ChunkXYZ = tuple[float, ...]
else:  # the codec needs the fixed length: 45 floats
    ChunkXYZ = tuple[(float,) * (3 * CHUNK_POINTS)]


def replay_id(key: int) -> str:
    """The id of the taught path with ``key`` (8 hex digits, safe as a file name)."""
    return f"{key:08x}"


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer within [{lo}, {hi}], got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ReplayChunk:
    """Points ``index * CHUNK_POINTS`` ... of the path ``key``: ``count`` points (x, y, z) [m] in ``xyz_m``
    (3 * CHUNK_POINTS numbers, the unused ones 0). A chunk of another key empties the loop's buffer first."""

    key: int
    index: int
    count: int
    xyz_m: ChunkXYZ

    def __post_init__(self) -> None:
        object.__setattr__(self, "key", _check_int("key", self.key, 0, MAX_REPLAY_KEY))
        object.__setattr__(self, "index", _check_int("index", self.index, 0, MAX_REPLAY_CHUNKS - 1))
        object.__setattr__(self, "count", _check_int("count", self.count, 1, CHUNK_POINTS))
        xyz = tuple(float(v) for v in self.xyz_m)
        if len(xyz) != 3 * CHUNK_POINTS or not all(math.isfinite(v) and abs(v) <= MAX_POSITION_M for v in xyz):
            raise ValueError(f"xyz_m must be {3 * CHUNK_POINTS} finite numbers within +-{MAX_POSITION_M:g} m")
        if self.index * CHUNK_POINTS + self.count > MAX_REPLAY_POINTS:
            raise ValueError(f"index: the path would exceed {MAX_REPLAY_POINTS} points")
        object.__setattr__(self, "xyz_m", xyz)


@dataclass(frozen=True)
class ReplayStart:
    """Replay the path ``key`` of ``points`` points (all its chunks must have arrived, else refused) at
    ``speed`` times its taught timing, the anchor held by ``stiffness_n_per_m`` [N/m] (None: the default)."""

    key: int
    points: int
    speed: float = 1.0
    stiffness_n_per_m: Vec3 | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "key", _check_int("key", self.key, 0, MAX_REPLAY_KEY))
        object.__setattr__(self, "points", _check_int("points", self.points, 2, MAX_REPLAY_POINTS))
        lo, hi = REPLAY_SPEED_BOUNDS
        s = float(self.speed)
        if not (math.isfinite(s) and lo <= s <= hi):
            raise ValueError(f"speed must be within [{lo:g}, {hi:g}], got {self.speed!r}")
        object.__setattr__(self, "speed", s)
        if self.stiffness_n_per_m is not None:
            k = check_vec3("stiffness_n_per_m", self.stiffness_n_per_m, *GAIN_BOUNDS["stiffness_n_per_m"])
            object.__setattr__(self, "stiffness_n_per_m", k)


@dataclass(frozen=True)
class ReplayStop:
    """End the running replay: the arm holds where its set-point is (mode hold)."""


@dataclass(frozen=True)
class ReplayStatus:
    """A running replay: its path's key, the phase, and the progress through that phase (0-1)."""

    key: int
    phase: ReplayPhase
    progress: float


ReplayCommand = ReplayChunk | ReplayStart | ReplayStop


#: Most keep-out planes a ``FixturesConfig`` holds (one constant: the IPC sample, the API and the page use it).
MAX_FIXTURE_PLANES = 6
#: Fixture points and box corners stay within +-this per axis [m] (the arms reach about 1 m from the base).
FIXTURE_BOUND_M = 2.0


def _unit_normal(name: str, value: object) -> Vec3:
    n = check_vec3(name, value, -1.0e3, 1.0e3)
    scale = max(abs(c) for c in n)  # scaled first: a denormal normal would square to zero
    if scale == 0.0:
        raise ValueError(f"{name} must be a non-zero vector")
    scaled = [c / scale for c in n]
    norm = math.sqrt(sum(c * c for c in scaled))
    return (scaled[0] / norm, scaled[1] / norm, scaled[2] / norm)


@dataclass(frozen=True)
class FixturePlane:
    """A keep-out plane through point_m [m] (base axes); ``normal`` points into the allowed side (normalised)."""

    point_m: Vec3
    normal: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_m", check_vec3("point_m", self.point_m, -FIXTURE_BOUND_M, FIXTURE_BOUND_M))
        object.__setattr__(self, "normal", _unit_normal("normal", self.normal))


@dataclass(frozen=True)
class FixtureBox:
    """A keep-in box, axis-aligned in base axes: min_m < max_m on every axis [m]."""

    min_m: Vec3
    max_m: Vec3

    def __post_init__(self) -> None:
        lo = check_vec3("min_m", self.min_m, -FIXTURE_BOUND_M, FIXTURE_BOUND_M)
        hi = check_vec3("max_m", self.max_m, -FIXTURE_BOUND_M, FIXTURE_BOUND_M)
        for i, axis in enumerate(AXES):
            if not lo[i] < hi[i]:
                raise ValueError(f"max_m must exceed min_m on every axis: {axis} has {lo[i]:g} >= {hi[i]:g}")
        object.__setattr__(self, "min_m", lo)
        object.__setattr__(self, "max_m", hi)


@dataclass(frozen=True)
class FixturesConfig:
    """The virtual fixtures (``controller.fixtures``): up to ``MAX_FIXTURE_PLANES`` keep-out planes and an
    optional keep-in box, enforced in the admittance law in every mode. Empty = none. The loop refuses
    (``CommandRefused``) a configuration whose allowed region does not contain the present set-point."""

    planes: tuple[FixturePlane, ...] = ()
    box: FixtureBox | None = None

    def __post_init__(self) -> None:
        planes = tuple(self.planes)
        if len(planes) > MAX_FIXTURE_PLANES:
            raise ValueError(f"planes must be at most {MAX_FIXTURE_PLANES}, got {len(planes)}")
        if not all(isinstance(p, FixturePlane) for p in planes):
            raise ValueError("planes must be FixturePlane values")
        if self.box is not None and not isinstance(self.box, FixtureBox):
            raise ValueError("box must be a FixtureBox or None")
        object.__setattr__(self, "planes", planes)


@dataclass(frozen=True)
class StabilitySetting:
    """Turn the stability guard (``controller.stability``) on or off (on by default)."""

    enabled: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled must be a bool, got {self.enabled!r}")


@dataclass(frozen=True)
class StabilityState:
    """The stability guard after a step: enabled, active (it has raised the damping: damping_scale > 1),
    damping_scale (1..``controller.stability.MAX_DAMPING_SCALE``) and stiffness_scale (its bound..1)."""

    enabled: bool = True
    active: bool = False
    damping_scale: float = 1.0
    stiffness_scale: float = 1.0


#: Everything a front end may send the control loop (world commands: simulated backends only).
Command = (
    ControlRequest
    | ArmCommand
    | PayloadConfig
    | SensorRebias
    | ReplayCommand
    | WorldCommand
    | FixturesConfig
    | StabilitySetting
)


class CommandRefused(Exception):
    """The loop refused a command in its current state (e.g. enable while faulted); ``args[0]`` is why."""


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
    fixtures); stability: the stability guard's state.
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
