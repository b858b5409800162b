"""Request and response bodies of the REST/WebSocket API (pydantic), and their mapping to the frozen
controller/world types. Bounds come from ``controller.types`` and ``hardware.world`` so that the
OpenAPI document states exactly what the loop accepts (``GET /api/config`` serves the same numbers).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from controller.commands import FIXTURE_BOUND_M, MAX_FIXTURE_PLANES, FixtureBox, FixturePlane, FixturesConfig
from controller.types import GAIN_BOUNDS, MAX_TARGET_FORCE_N, GainsChange, ModeCommand
from hardware.world import (
    MAX_DURATION_S,
    MAX_EXTERNAL_FORCE_N,
    MAX_PAYLOAD_KG,
    MAX_POSITION_M,
    OBSTACLE_DAMPING_BOUNDS,
    OBSTACLE_RADIUS_BOUNDS_M,
    OBSTACLE_STIFFNESS_BOUNDS,
    WALL_DAMPING_BOUNDS,
    WALL_STIFFNESS_BOUNDS,
    ExternalForce,
    LinkName,
    Obstacle,
    ObstacleShape,
    Payload,
    Wall,
)
from server.formats.state import Vec3Out


def vec3_body(lo: float, hi: float) -> Any:
    """A JSON list of 3 finite floats, each within [lo, hi] (a request body's vector)."""
    item = Annotated[float, Field(ge=lo, le=hi, allow_inf_nan=False)]
    return Annotated[list[item], Field(min_length=3, max_length=3)]  # type: ignore[valid-type]


Finite = Annotated[float, Field(allow_inf_nan=False)]


class Body(BaseModel):
    """Request bodies: strict (no true -> 1.0, no "1" -> 1.0), unknown fields refused."""

    model_config = ConfigDict(extra="forbid", strict=True)


class ModeBody(Body):
    mode: Literal["follow", "hold", "adapt", "push"]
    axis: Literal["x", "y", "z"] = "x"
    target_force_n: Annotated[float, Field(ge=-MAX_TARGET_FORCE_N, le=MAX_TARGET_FORCE_N, allow_inf_nan=False)] = 0.0

    def to_command(self) -> ModeCommand:
        return ModeCommand(self.mode, self.axis, self.target_force_n)


class GainsBody(Body):
    """Any of the three gains, three values (x, y, z) each; the others keep their current values."""

    stiffness_n_per_m: vec3_body(*GAIN_BOUNDS["stiffness_n_per_m"]) | None = None  # type: ignore[valid-type]
    damping_ns_per_m: vec3_body(*GAIN_BOUNDS["damping_ns_per_m"]) | None = None  # type: ignore[valid-type]
    mass_kg: vec3_body(*GAIN_BOUNDS["mass_kg"]) | None = None  # type: ignore[valid-type]

    def to_change(self) -> GainsChange:
        """The partial change the loop merges onto the gains in force when it applies it."""
        return GainsChange(**{k: tuple(v) for k, v in self.model_dump().items() if v is not None})


class AcquireBody(Body):
    owner: Annotated[str, Field(min_length=1, max_length=64)] = "api"
    force: bool = False


class PayloadBody(Body):
    mass_kg: Annotated[float, Field(ge=0.0, le=MAX_PAYLOAD_KG, allow_inf_nan=False)]

    def to_world(self) -> Payload:
        return Payload(self.mass_kg)


class PayloadConfigBody(Body):
    """The mass the hand holds [kg] (0: none); both force estimates take its weight out."""

    mass_kg: Annotated[float, Field(ge=0.0, le=MAX_PAYLOAD_KG, allow_inf_nan=False)]


class PayloadOut(BaseModel):
    """``POST /api/payload/identify``: the held mass from the wrist sensor (null without one) and from the motor
    currents with what their friction band can hide [kg]; ``mass_kg``: the one stored as the payload."""

    mass_kg: float
    sensor_mass_kg: float | None
    current_mass_kg: float | None
    current_uncertainty_kg: float | None
    samples: int
    duration_s: float


class ExternalForceBody(Body):
    """A push [N] (base axes) on the hand, or (``link``: ``link1``..the arm's last) on that link at ``point_m`` [m]
    in its frame (the frame of the joint that moves it; only with a link)."""

    force_n: vec3_body(-MAX_EXTERNAL_FORCE_N, MAX_EXTERNAL_FORCE_N)  # type: ignore[valid-type]
    duration_s: Annotated[float, Field(ge=0.0, le=MAX_DURATION_S, allow_inf_nan=False)] | None = None
    link: LinkName | None = None
    point_m: vec3_body(-MAX_POSITION_M, MAX_POSITION_M) = [0.0, 0.0, 0.0]  # type: ignore[valid-type]

    def to_world(self, now_s: float) -> ExternalForce:
        return ExternalForce(
            tuple(self.force_n),  # type: ignore[arg-type]
            start_s=now_s,
            duration_s=self.duration_s,
            link=self.link,
            point_m=tuple(self.point_m),  # type: ignore[arg-type]
        )


_WALL = Wall()  # the defaults


def _bounded(bounds: tuple[float, float]) -> Any:
    return Annotated[float, Field(ge=bounds[0], le=bounds[1], allow_inf_nan=False)]


class WallBody(Body):
    enabled: bool = True
    point_m: vec3_body(-MAX_POSITION_M, MAX_POSITION_M) = list(_WALL.point_m)  # type: ignore[valid-type]
    #: Any non-zero vector (normalised by the server); the schema says "not all zeros" so that generated
    #: clients (and schemathesis) know the one value it refuses.
    normal: Annotated[
        vec3_body(-1.0, 1.0),  # type: ignore[valid-type]
        Field(json_schema_extra={"not": {"items": {"const": 0.0}}}),
    ] = list(_WALL.normal)
    stiffness_n_per_m: _bounded(WALL_STIFFNESS_BOUNDS) = _WALL.stiffness_n_per_m  # type: ignore[valid-type]
    damping_ns_per_m: _bounded(WALL_DAMPING_BOUNDS) = _WALL.damping_ns_per_m  # type: ignore[valid-type]

    def to_world(self) -> Wall:
        return Wall(
            self.enabled,
            tuple(self.point_m),  # type: ignore[arg-type]
            tuple(self.normal),  # type: ignore[arg-type]
            self.stiffness_n_per_m,
            self.damping_ns_per_m,
        )


_OBSTACLE = Obstacle()  # the defaults


class ObstacleBody(Body):
    """A fixed obstacle any link may run into: a sphere (``center_m``, ``radius_m``) or a plane (``point_m``,
    ``normal`` out of the obstacle's inside, as the wall's); a spring-damper that only pushes."""

    enabled: bool = True
    shape: ObstacleShape = _OBSTACLE.shape
    center_m: vec3_body(-MAX_POSITION_M, MAX_POSITION_M) = list(_OBSTACLE.center_m)  # type: ignore[valid-type]
    radius_m: _bounded(OBSTACLE_RADIUS_BOUNDS_M) = _OBSTACLE.radius_m  # type: ignore[valid-type]
    point_m: vec3_body(-MAX_POSITION_M, MAX_POSITION_M) = list(_OBSTACLE.point_m)  # type: ignore[valid-type]
    normal: Annotated[
        vec3_body(-1.0, 1.0),  # type: ignore[valid-type]
        Field(json_schema_extra={"not": {"items": {"const": 0.0}}}),
    ] = list(_OBSTACLE.normal)
    stiffness_n_per_m: _bounded(OBSTACLE_STIFFNESS_BOUNDS) = _OBSTACLE.stiffness_n_per_m  # type: ignore[valid-type]
    damping_ns_per_m: _bounded(OBSTACLE_DAMPING_BOUNDS) = _OBSTACLE.damping_ns_per_m  # type: ignore[valid-type]

    def to_world(self) -> Obstacle:
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in self.model_dump().items()}
        return Obstacle(**fields)


class FixturePlaneBody(Body):
    """A keep-out plane: through point_m [m], ``normal`` into the allowed side (any non-zero vector)."""

    name: Annotated[str, Field(min_length=1, max_length=32)]
    point_m: vec3_body(-FIXTURE_BOUND_M, FIXTURE_BOUND_M)  # type: ignore[valid-type]
    normal: Annotated[
        vec3_body(-1.0, 1.0),  # type: ignore[valid-type]
        Field(json_schema_extra={"not": {"items": {"const": 0.0}}}),
    ]


class FixtureBoxBody(Body):
    """A keep-in box, axis-aligned in base axes: min_m < max_m on every axis [m]."""

    min_m: vec3_body(-FIXTURE_BOUND_M, FIXTURE_BOUND_M)  # type: ignore[valid-type]
    max_m: vec3_body(-FIXTURE_BOUND_M, FIXTURE_BOUND_M)  # type: ignore[valid-type]


class FixturesBody(Body):
    """The virtual fixtures: keep-out planes and an optional keep-in box (null: none)."""

    planes: Annotated[list[FixturePlaneBody], Field(max_length=MAX_FIXTURE_PLANES)] = []
    box: FixtureBoxBody | None = None

    def to_command(self) -> FixturesConfig:
        """The loop's value; ValueError naming the field (``planes[i].normal``, ``box.max_m``)."""
        planes = []
        for i, p in enumerate(self.planes):
            try:
                planes.append(FixturePlane(tuple(p.point_m), tuple(p.normal)))  # type: ignore[arg-type]
            except ValueError as exc:
                raise ValueError(f"planes[{i}].{exc}") from None
        box = None
        if self.box is not None:
            try:
                box = FixtureBox(tuple(self.box.min_m), tuple(self.box.max_m))  # type: ignore[arg-type]
            except ValueError as exc:
                raise ValueError(f"box.{exc}") from None
        return FixturesConfig(tuple(planes), box)


class FixturesOut(BaseModel):
    """``GET /api/fixtures``: the fixtures in force (normals normalised)."""

    planes: list[FixturePlaneBody]
    box: FixtureBoxBody | None


class StabilityBody(Body):
    enabled: bool


class RecordingBody(Body):
    #: What recorder.ID_PATTERN accepts (no dot: it would shadow the ".mcap" / ".csv" suffix of the download).
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")] | None = None


# --- responses --------------------------------------------------------------------------------------
class Error(BaseModel):
    detail: str


class Ok(BaseModel):
    ok: bool = True


class ControlHealth(BaseModel):
    """The process that runs the control loop: its pid, whether it ticks (a new tick within 0.3 s), its tick."""

    pid: int | None
    alive: bool
    ticks: int


class Health(BaseModel):
    """status: ``ok`` when the loop ticks, ``starting`` before its first tick, ``control_lost`` when it stopped;
    pages_resynced: operator pages that took in nothing for a second, resynchronised (closed so that they reconnect,
    or sent no plots until they caught up: ``web.delivery``);
    loop_lag_ms: the console's event loop at its latest over the last 10 s (``server.console.lag``)."""

    status: Literal["ok", "starting", "control_lost"]
    backend: str
    ticks: int
    control: ControlHealth
    console_pid: int
    pages_resynced: int = 0
    loop_lag_ms: float = 0.0
    #: True when this answer came over TLS (``https``); false over plain HTTP (loopback, or ``--insecure-http``).
    tls: bool = False


class LeaseOut(BaseModel):
    lease: str
    owner: str


class JointOut(BaseModel):
    name: str
    q_min_rad: float
    q_max_rad: float
    max_speed_rad_s: float


class GainsPreset(BaseModel):
    stiffness_n_per_m: Vec3Out
    damping_ns_per_m: Vec3Out
    mass_kg: Vec3Out


class ConfigOut(BaseModel):
    backend: str
    simulated: bool
    arm: str
    rate_hz: float
    joints: list[JointOut]
    task_axes: list[bool]
    modes: dict[str, GainsPreset]
    gain_bounds: dict[str, list[float]]
    max_target_force_n: float
    max_external_force_n: float
    lease_timeout_s: float
    read_requires_token: bool
