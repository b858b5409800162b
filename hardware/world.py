"""What the simulated world contains besides the arm, as frozen values any thread may swap in.

Values only (no simulator here), so the page, the server and the CAN path may import them without
``hardware.sim``. The simulator reads the current values at each physics step; ``SimArm.set_world``
replaces a whole value (atomic reference assignment), so the control thread never sees a half-written
world. Forces and positions are in base axes. The bounds below are the one source of each limit (the
REST schemas derive theirs from them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal, get_args

from hardware.values import Vec3, check_float, check_vec3

#: Largest force [N] a simulated person may apply (well above the 150 N default force limit).
MAX_EXTERNAL_FORCE_N = 500.0
#: Largest payload [kg].
MAX_PAYLOAD_KG = 20.0
#: Longest push [s].
MAX_DURATION_S = 3600.0
#: Wall and hand-spring positions stay within +-this in each axis [m].
MAX_POSITION_M = 5.0
#: Bounds of the wall's contact stiffness [N/m] and damping [N s/m].
WALL_STIFFNESS_BOUNDS = (0.0, 1e6)
WALL_DAMPING_BOUNDS = (0.0, 1e4)
#: Bounds of the hand spring's stiffness [N/m] and damping [N s/m].
SPRING_STIFFNESS_BOUNDS = (0.0, 5000.0)
SPRING_DAMPING_BOUNDS = (0.0, 500.0)


@dataclass(frozen=True)
class Payload:
    """A point mass [kg] held at the end-effector origin (0 = none)."""

    mass_kg: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", check_float("mass_kg", self.mass_kg, 0.0, MAX_PAYLOAD_KG))


@dataclass(frozen=True)
class ExternalForce:
    """A person's push on the hand [N], from ``start_s`` (sim time) for ``duration_s`` (None = until
    replaced)."""

    force_n: Vec3 = (0.0, 0.0, 0.0)
    start_s: float = 0.0
    duration_s: float | None = None

    def __post_init__(self) -> None:
        lim = MAX_EXTERNAL_FORCE_N
        object.__setattr__(self, "force_n", check_vec3("force_n", self.force_n, -lim, lim))
        if self.duration_s is not None:
            object.__setattr__(self, "duration_s", check_float("duration_s", self.duration_s, 0.0, MAX_DURATION_S))


@dataclass(frozen=True)
class HandSpring:
    """A spring pulling the hand toward ``target_m`` (the browser's drag gizmo) [N/m]; None = released."""

    target_m: Vec3 | None = None
    stiffness_n_per_m: float = 200.0
    damping_ns_per_m: float = 10.0

    def __post_init__(self) -> None:
        if self.target_m is not None:
            target = check_vec3("target_m", self.target_m, -MAX_POSITION_M, MAX_POSITION_M)
            object.__setattr__(self, "target_m", target)
        k = check_float("stiffness_n_per_m", self.stiffness_n_per_m, *SPRING_STIFFNESS_BOUNDS)
        object.__setattr__(self, "stiffness_n_per_m", k)
        d = check_float("damping_ns_per_m", self.damping_ns_per_m, *SPRING_DAMPING_BOUNDS)
        object.__setattr__(self, "damping_ns_per_m", d)


@dataclass(frozen=True)
class Wall:
    """A spring-damper contact plane: points p with (p - point_m) . normal > 0 are inside the wall.

    The wall pushes the hand back along -normal with stiffness [N/m] times penetration plus damping
    on the penetration rate; it only pushes (never pulls). ``enabled`` False = no wall.
    """

    enabled: bool = False
    point_m: Vec3 = (0.6, 0.0, 0.0)
    normal: Vec3 = (1.0, 0.0, 0.0)
    stiffness_n_per_m: float = 5000.0
    damping_ns_per_m: float = 50.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_m", check_vec3("point_m", self.point_m, -MAX_POSITION_M, MAX_POSITION_M))
        n = check_vec3("normal", self.normal, -1.0, 1.0)
        scale = max(abs(c) for c in n)  # scaled first: a denormal normal would square to zero
        if scale == 0.0:
            raise ValueError("normal must be a non-zero vector")
        scaled = [c / scale for c in n]
        norm = math.sqrt(sum(c * c for c in scaled))
        object.__setattr__(self, "normal", tuple(c / norm for c in scaled))
        k = check_float("stiffness_n_per_m", self.stiffness_n_per_m, *WALL_STIFFNESS_BOUNDS)
        object.__setattr__(self, "stiffness_n_per_m", k)
        d = check_float("damping_ns_per_m", self.damping_ns_per_m, *WALL_DAMPING_BOUNDS)
        object.__setattr__(self, "damping_ns_per_m", d)


DriveFaultKind = Literal["emcy", "reboot", "heartbeat_loss"]
DRIVE_FAULT_KINDS: tuple[DriveFaultKind, ...] = get_args(DriveFaultKind)
#: How long an injected ``heartbeat_loss`` silences the drive's heartbeat [s] (3 of its 100 ms periods are lost).
HEARTBEAT_LOSS_S = 0.6


@dataclass(frozen=True)
class DriveFault:
    """A fault of one emulated drive (``can-sim`` only; ``hardware.elmo.emulator``), CANopen ``node`` 1-127: ``emcy``
    (an emergency, 0x7300 sensor, cleared by a fault reset), ``reboot`` (a power cycle: boot-up, defaults) or
    ``heartbeat_loss`` (its heartbeat stops for ``HEARTBEAT_LOSS_S``, then comes back)."""

    node: int
    kind: DriveFaultKind

    def __post_init__(self) -> None:
        if isinstance(self.node, bool) or not isinstance(self.node, int) or not 1 <= self.node <= 127:
            raise ValueError(f"node must be a CANopen node id 1-127, got {self.node!r}")
        if self.kind not in DRIVE_FAULT_KINDS:
            raise ValueError(f"kind must be one of {DRIVE_FAULT_KINDS}, got {self.kind!r}")


WorldCommand = Payload | ExternalForce | HandSpring | Wall | DriveFault


@dataclass(frozen=True)
class SimWorld:
    """Everything the simulated arm's world holds at one instant (one immutable value, swapped whole)."""

    payload: Payload = Payload()
    force: ExternalForce = ExternalForce()
    spring: HandSpring = HandSpring()
    wall: Wall = Wall()


def with_command(world: SimWorld, cmd: WorldCommand) -> SimWorld:
    """``world`` with the part that ``cmd`` names replaced; ValueError for anything else."""
    if isinstance(cmd, Payload):
        return replace(world, payload=cmd)
    if isinstance(cmd, ExternalForce):
        return replace(world, force=cmd)
    if isinstance(cmd, HandSpring):
        return replace(world, spring=cmd)
    if isinstance(cmd, Wall):
        return replace(world, wall=cmd)
    if isinstance(cmd, DriveFault):
        raise ValueError(f"a drive fault needs emulated drives (the can-sim backend), got {cmd!r}")
    raise ValueError(f"cmd must be a Payload, ExternalForce, HandSpring or Wall, got {cmd!r}")
