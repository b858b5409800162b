"""The commands every front end sends the control loop (``Command``): arm actions, payload, sensor re-bias, teach and
replay, virtual fixtures, the stability guard's switch (and the world commands of ``hardware.world``).

Everything here is immutable and checked on construction: an invalid value raises ``ValueError`` naming the
parameter. The loop answers a command it cannot carry out in its current state with ``CommandRefused`` (its
reason in ``args[0]``); the server maps that to 409. Vectors are per translational axis (x, y, z), base axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, get_args

from controller.collision_values import CollisionSetting
from controller.types import AXES, GAIN_BOUNDS, ControlRequest
from hardware.values import Vec3, check_vec3
from hardware.world import MAX_PAYLOAD_KG, MAX_POSITION_M, WorldCommand

ArmAction = Literal["enable", "disable", "stop", "reset"]
ARM_ACTIONS: tuple[ArmAction, ...] = get_args(ArmAction)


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
    | CollisionSetting
)


class CommandRefused(Exception):
    """The loop refused a command in its current state (e.g. enable while faulted); ``args[0]`` is why."""
