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
#: Bounds of the fixed obstacle's radius [m], contact stiffness [N/m] and damping [N s/m].
OBSTACLE_RADIUS_BOUNDS_M = (0.001, 2.0)
OBSTACLE_STIFFNESS_BOUNDS = WALL_STIFFNESS_BOUNDS
OBSTACLE_DAMPING_BOUNDS = WALL_DAMPING_BOUNDS

#: The links a push may act on (the URDF's ``link1``..``linkN``, ``hardware.model.arm_urdf``; an arm has at most
#: ``len(LINK_NAMES)`` joints here, the sim refuses a link beyond its own).
LinkName = Literal["link1", "link2", "link3", "link4", "link5", "link6", "link7", "link8"]
LINK_NAMES: tuple[LinkName, ...] = get_args(LinkName)
ObstacleShape = Literal["sphere", "plane"]
OBSTACLE_SHAPES: tuple[ObstacleShape, ...] = get_args(ObstacleShape)


@dataclass(frozen=True)
class Payload:
    """A point mass [kg] held at the end-effector origin (0 = none)."""

    mass_kg: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", check_float("mass_kg", self.mass_kg, 0.0, MAX_PAYLOAD_KG))


@dataclass(frozen=True)
class ExternalForce:
    """A person's push [N] (base axes), from ``start_s`` (sim time) for ``duration_s`` (None = until replaced).

    ``link`` None: on the hand (the end-effector origin). Else on that link (``link3``: the body joint 3 moves, the
    frame of joint 3) at ``point_m`` [m] in the link's frame (default its origin); the joints take J_point^T f,
    the joints beyond the link nothing. ``point_m`` needs a link (a hand push acts at the hand's origin).
    """

    force_n: Vec3 = (0.0, 0.0, 0.0)
    start_s: float = 0.0
    duration_s: float | None = None
    link: LinkName | None = None
    point_m: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        lim = MAX_EXTERNAL_FORCE_N
        object.__setattr__(self, "force_n", check_vec3("force_n", self.force_n, -lim, lim))
        if self.duration_s is not None:
            object.__setattr__(self, "duration_s", check_float("duration_s", self.duration_s, 0.0, MAX_DURATION_S))
        if self.link is not None and self.link not in LINK_NAMES:
            raise ValueError(f"link must be one of {', '.join(LINK_NAMES)} (or null: the hand), got {self.link!r}")
        point = check_vec3("point_m", self.point_m, -MAX_POSITION_M, MAX_POSITION_M)
        if self.link is None and any(point):
            raise ValueError(f"point_m needs a link (a push on the hand acts at its origin), got {point}")
        object.__setattr__(self, "point_m", point)

    def link_index(self) -> int | None:
        """The link's joint number (``link3``: 3), or None for the hand."""
        return None if self.link is None else LINK_NAMES.index(self.link) + 1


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
        object.__setattr__(self, "normal", _unit("normal", self.normal))
        k = check_float("stiffness_n_per_m", self.stiffness_n_per_m, *WALL_STIFFNESS_BOUNDS)
        object.__setattr__(self, "stiffness_n_per_m", k)
        d = check_float("damping_ns_per_m", self.damping_ns_per_m, *WALL_DAMPING_BOUNDS)
        object.__setattr__(self, "damping_ns_per_m", d)


@dataclass(frozen=True)
class Obstacle:
    """A fixed spring-damper obstacle that any link of the arm may run into (each link a capsule of radius
    ``hardware.model.LINK_RADIUS_M`` around the segment from its joint to the next; the hand's link to the tool point).

    ``sphere``: centre ``center_m``, radius ``radius_m``; it pushes a link out along the line from its centre.
    ``plane``: like ``Wall``, points p with (p - point_m) . normal > 0 are inside; it pushes along -normal.
    The push is stiffness [N/m] times penetration plus damping on the penetration rate, never a pull.
    ``enabled`` False = no obstacle.
    """

    enabled: bool = False
    shape: ObstacleShape = "sphere"
    center_m: Vec3 = (0.5, 0.0, 0.3)
    radius_m: float = 0.1
    point_m: Vec3 = (0.0, 0.0, 0.0)
    normal: Vec3 = (0.0, 0.0, -1.0)
    stiffness_n_per_m: float = 5000.0
    damping_ns_per_m: float = 50.0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled must be true or false, got {self.enabled!r}")
        if self.shape not in OBSTACLE_SHAPES:
            raise ValueError(f"shape must be one of {OBSTACLE_SHAPES}, got {self.shape!r}")
        lim = MAX_POSITION_M
        object.__setattr__(self, "center_m", check_vec3("center_m", self.center_m, -lim, lim))
        object.__setattr__(self, "radius_m", check_float("radius_m", self.radius_m, *OBSTACLE_RADIUS_BOUNDS_M))
        object.__setattr__(self, "point_m", check_vec3("point_m", self.point_m, -lim, lim))
        object.__setattr__(self, "normal", _unit("normal", self.normal))
        k = check_float("stiffness_n_per_m", self.stiffness_n_per_m, *OBSTACLE_STIFFNESS_BOUNDS)
        object.__setattr__(self, "stiffness_n_per_m", k)
        d = check_float("damping_ns_per_m", self.damping_ns_per_m, *OBSTACLE_DAMPING_BOUNDS)
        object.__setattr__(self, "damping_ns_per_m", d)


def _unit(name: str, value: object) -> Vec3:
    """``value`` (3 numbers within +-1, not all zero) scaled to unit length; ValueError naming ``name``."""
    n = check_vec3(name, value, -1.0, 1.0)
    scale = max(abs(c) for c in n)  # scaled first: a denormal normal would square to zero
    if scale == 0.0:
        raise ValueError(f"{name} must be a non-zero vector")
    x, y, z = (c / scale for c in n)
    norm = math.sqrt(x * x + y * y + z * z)
    return (x / norm, y / norm, z / norm)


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


WorldCommand = Payload | ExternalForce | HandSpring | Wall | Obstacle | DriveFault


@dataclass(frozen=True)
class SimWorld:
    """Everything the simulated arm's world holds at one instant (one immutable value, swapped whole)."""

    payload: Payload = Payload()
    force: ExternalForce = ExternalForce()
    spring: HandSpring = HandSpring()
    wall: Wall = Wall()
    obstacle: Obstacle = Obstacle()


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
    if isinstance(cmd, Obstacle):
        return replace(world, obstacle=cmd)
    if isinstance(cmd, DriveFault):
        raise ValueError(f"a drive fault needs emulated drives (the can-sim backend), got {cmd!r}")
    raise ValueError(f"cmd must be a Payload, ExternalForce, HandSpring, Wall or Obstacle, got {cmd!r}")
