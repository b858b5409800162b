"""The console's answers as frozen values, field for field as its OpenAPI document says.

``SCHEMA`` names the component of the console's ``/openapi.json`` each class mirrors;
``tests/test_client_schema.py`` checks every field (name, type, nullability) against a served console, so a
field added or changed on either side fails there. Units are in the names, as on the console: ``_m``,
``_n``, ``_rad``, ``_s``, ``_kg``. Vectors in base axes are (x, y, z); joint vectors have one value per joint.
A value the arm could not measure (a faulted reading's NaN) is None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

Mode = Literal["follow", "hold", "adapt", "push"]
Axis = Literal["x", "y", "z"]
Vec3 = tuple[float, float, float]
#: A measured vector: None where the reading was not finite.
MaybeVec3 = tuple[float | None, float | None, float | None]


@dataclass(frozen=True)
class Fault:
    SCHEMA: ClassVar[str] = "FaultOut"
    code: str
    message: str
    t_s: float


@dataclass(frozen=True)
class Gains:
    """Admittance gains per axis: stiffness K [N/m], damping D [N s/m], virtual mass M [kg]."""

    SCHEMA: ClassVar[str] = "GainsOut"
    stiffness_n_per_m: Vec3
    damping_ns_per_m: Vec3
    mass_kg: Vec3


@dataclass(frozen=True)
class LoopStats:
    """The loop's timing: rates [Hz], p99 of the period and of the tick [ms], overruns; ``compute_p99_ms`` the p99
    of a tick's compute time over the last second and ``budget_used`` that over the period."""

    SCHEMA: ClassVar[str] = "LoopOut"
    rate_hz: float
    achieved_rate_hz: float
    period_p99_ms: float
    tick_p99_ms: float
    overruns: int
    ticks: int
    compute_p99_ms: float
    budget_used: float


@dataclass(frozen=True)
class ControlStatus:
    """The control lock: held or not, and by whom (the ``owner`` given to ``control()``)."""

    SCHEMA: ClassVar[str] = "ControlOut"
    held: bool
    owner: str | None


@dataclass(frozen=True)
class Replay:
    """A running replay: the taught path's id, ``approach`` or ``path``, progress 0-1."""

    SCHEMA: ClassVar[str] = "ReplayOut"
    id: str
    phase: Literal["approach", "path"]
    progress: float


@dataclass(frozen=True)
class Stability:
    SCHEMA: ClassVar[str] = "StabilityOut"
    enabled: bool
    active: bool
    damping_scale: float
    stiffness_scale: float


@dataclass(frozen=True)
class Collision:
    """Whole-arm contact detection: on, watching now, its reflex (``stop`` / ``retract``) and sensitivity, the
    friction band's multiplier; per joint the external torque no hand force explains and its threshold [N m]; the
    hand force and its threshold [N]; the link the last contact was on (None: none since the last reset); whether
    the ``retract`` reflex is backing off now."""

    SCHEMA: ClassVar[str] = "CollisionOut"
    enabled: bool
    armed: bool
    reaction: Literal["stop", "retract"]
    sensitivity: float
    margin: float
    residual_nm: tuple[float | None, ...]
    threshold_nm: tuple[float | None, ...]
    hand_n: float | None
    hand_threshold_n: float | None
    link: str | None
    retracting: bool


@dataclass(frozen=True)
class State:
    """One tick of the loop (``GET /api/state``, each sample of ``stream()``)."""

    SCHEMA: ClassVar[str] = "StateOut"
    tick: int
    t_s: float | None
    backend: str
    mode: Literal["follow", "hold", "adapt", "push", "replay"]
    axis: Axis
    target_force_n: float
    enabled: bool
    stopped: bool
    faults: tuple[Fault, ...]
    q_rad: tuple[float | None, ...]
    dq_rad_s: tuple[float | None, ...]
    current_a: tuple[float | None, ...]
    wrench_n: MaybeVec3
    force_detectable: bool
    ee_position_m: MaybeVec3
    setpoint_m: MaybeVec3
    gains: Gains
    loop: LoopStats
    control: ControlStatus
    notes: tuple[str, ...]
    force_current_n: MaybeVec3 | None
    force_difference_n: MaybeVec3 | None
    force_drift: bool
    payload_kg: float
    anchor_m: MaybeVec3
    fixture_distance_m: float | None
    stability: Stability
    replay: Replay | None = None
    #: Whole-arm contact detection (None from a console whose controller does not run it).
    collision: Collision | None = None

    @property
    def fault_codes(self) -> tuple[str, ...]:
        return tuple(f.code for f in self.faults)


@dataclass(frozen=True)
class Joint:
    SCHEMA: ClassVar[str] = "JointOut"
    name: str
    q_min_rad: float
    q_max_rad: float
    max_speed_rad_s: float


@dataclass(frozen=True)
class GainsPreset:
    SCHEMA: ClassVar[str] = "GainsPreset"
    stiffness_n_per_m: Vec3
    damping_ns_per_m: Vec3
    mass_kg: Vec3


@dataclass(frozen=True)
class Config:
    """``GET /api/config``: what the console serves, its bounds and the lease timeout."""

    SCHEMA: ClassVar[str] = "ConfigOut"
    backend: str
    simulated: bool
    arm: str
    rate_hz: float
    joints: tuple[Joint, ...]
    task_axes: tuple[bool, ...]
    modes: dict[str, GainsPreset]
    gain_bounds: dict[str, tuple[float, ...]]
    max_target_force_n: float
    max_external_force_n: float
    lease_timeout_s: float
    read_requires_token: bool


@dataclass(frozen=True)
class ControlHealth:
    SCHEMA: ClassVar[str] = "ControlHealth"
    pid: int | None
    alive: bool
    ticks: int


@dataclass(frozen=True)
class Health:
    """``GET /api/health``: ``ok``, ``starting`` or ``control_lost``, the processes, how many operator pages the
    console resynchronised because they took in nothing for a second, and how late the console's event loop
    ran at worst over the last 10 s [ms]; ``tls``: the answer came over TLS (https)."""

    SCHEMA: ClassVar[str] = "Health"
    status: Literal["ok", "starting", "control_lost"]
    backend: str
    ticks: int
    control: ControlHealth
    console_pid: int
    pages_resynced: int = 0
    loop_lag_ms: float = 0.0
    tls: bool = False


@dataclass(frozen=True)
class Lease:
    SCHEMA: ClassVar[str] = "LeaseOut"
    lease: str
    owner: str


@dataclass(frozen=True)
class RecordingInfo:
    """A recording on the console: samples written, snapshots lost, start/stop [s since the epoch]; ``state``
    running, stopped or failed (a write failed, e.g. a full disk; the file ends there, readable) with its ``reason``."""

    SCHEMA: ClassVar[str] = "RecordingInfo"
    id: str
    name: str
    running: bool
    samples: int
    drops: int
    started_s: float
    stopped_s: float | None
    #: A console from before ``state`` existed does not send it: read from ``running`` then (``__post_init__``).
    state: Literal["running", "stopped", "failed"] = "running"
    reason: str | None = None

    def __post_init__(self) -> None:
        if not self.running and self.state == "running":
            object.__setattr__(self, "state", "stopped")


@dataclass(frozen=True)
class PayloadEstimate:
    """``identify_payload()``: the held mass from the wrist sensor and from the currents [kg]; ``mass_kg`` stored."""

    SCHEMA: ClassVar[str] = "PayloadOut"
    mass_kg: float
    sensor_mass_kg: float | None
    current_mass_kg: float | None
    current_uncertainty_kg: float | None
    samples: int
    duration_s: float


@dataclass(frozen=True)
class FixturePlane:
    """A keep-out plane through ``point_m``; ``normal`` points into the allowed side."""

    SCHEMA: ClassVar[str] = "FixturePlaneBody"
    name: str
    point_m: Vec3
    normal: Vec3


@dataclass(frozen=True)
class FixtureBox:
    """A keep-in box in base axes [m]."""

    SCHEMA: ClassVar[str] = "FixtureBoxBody"
    min_m: Vec3
    max_m: Vec3


@dataclass(frozen=True)
class Fixtures:
    SCHEMA: ClassVar[str] = "FixturesOut"
    planes: tuple[FixturePlane, ...]
    box: FixtureBox | None


@dataclass(frozen=True)
class TeachId:
    SCHEMA: ClassVar[str] = "TeachIdOut"
    id: str


@dataclass(frozen=True)
class TaughtPath:
    """A taught path: id (8 hex digits), name, duration [s], the state samples it was taught from."""

    SCHEMA: ClassVar[str] = "PathOut"
    id: str
    name: str
    duration_s: float
    samples: int


@dataclass(frozen=True)
class TaughtPathDetail:
    """With its samples: time from the start [s] and hand position [m] of each."""

    SCHEMA: ClassVar[str] = "PathDetailOut"
    id: str
    name: str
    duration_s: float
    samples: int
    t_s: tuple[float, ...]
    position_m: tuple[Vec3, ...]


@dataclass(frozen=True)
class Ok:
    SCHEMA: ClassVar[str] = "Ok"
    ok: bool = True


#: Every value above that mirrors a component of the console's OpenAPI document.
ANSWERS: tuple[type, ...] = (
    Fault, Gains, LoopStats, ControlStatus, Replay, Stability, Collision, State, Joint, GainsPreset, Config,
    ControlHealth, Health, Lease, RecordingInfo, PayloadEstimate, FixturePlane, FixtureBox, Fixtures, TeachId,
    TaughtPath, TaughtPathDetail, Ok,
)  # fmt: skip
