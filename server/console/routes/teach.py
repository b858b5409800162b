"""Teach and replay (issue 12): ``POST /api/teach/start``, ``POST /api/teach/stop``, ``GET /api/teach``,
``GET /api/teach/{id}``, ``DELETE /api/teach/{id}``, ``POST /api/teach/{id}/replay``, ``POST /api/replay/stop``.

Paths are taught on the console side from the state stream and kept as JSON files (``server.console.teach``); a
replay is checked here and sent to the loop in chunks (``server.console.teach_service``): 404 unknown id, 413 a path
longer than the loop's buffer, 422 a bad body or a path the arm cannot reach (the reason in ``detail``), 409
when the loop refuses (not enabled, a chunk missing).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Path
from fastapi.responses import Response
from pydantic import BaseModel, Field
from starlette.convertors import Convertor, register_url_convertor

from controller.commands import REPLAY_SPEED_BOUNDS
from controller.types import GAIN_BOUNDS
from server.console.routes.deps import (
    READ,
    STATE,
    WRITE,
    Holder,
    HubDep,
    Reader,
    TeachDep,
    errors,
    field_error,
    state_response,
)
from server.console.schemas import Body, Ok, vec3_body
from server.console.teach import NAME_PATTERN
from server.errors import NotAvailable


class HexId(Convertor[str]):
    """A path id in the URL (8 hex digits): ``/api/teach/start`` is then never an id (GET on it is a 405)."""

    regex = "[0-9a-f]{8}"

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("teach_id", HexId())
router = APIRouter(prefix="/api")
PathId = Annotated[str, Path(pattern=r"^[0-9a-f]{8}$", description="a taught path's id (8 hex digits)")]


T = TypeVar("T")


def checked(make: Callable[[], T]) -> T:
    """``make()``; its ValueError becomes a 422 naming the field."""
    try:
        return make()
    except ValueError as exc:
        raise field_error(exc) from None


class Unprocessable(BaseModel):
    """422: a body that fails validation (FastAPI's list), or a path the arm cannot replay (the reason)."""

    detail: str | list[dict[str, Any]]


REPLAY = {**STATE, **WRITE, **errors(404, 413), 422: {"model": Unprocessable}}


class TeachStartBody(Body):
    name: Annotated[str, Field(pattern=NAME_PATTERN, description="1-64 of A-Z a-z 0-9 space _ . -")]


class TeachIdOut(BaseModel):
    id: str


class PathOut(BaseModel):
    """A taught path: id, name, duration [s], samples (the state samples it was taught from)."""

    id: str
    name: str
    duration_s: float
    samples: int


class PathDetailOut(PathOut):
    """With its samples: time from the start [s] and hand position [m] of each."""

    t_s: list[float]
    position_m: list[Annotated[list[float], Field(min_length=3, max_length=3)]]


class ReplayBody(Body):
    """speed: the taught timing's factor; stiffness_n_per_m: the anchor's spring per axis (null: 1000 N/m)."""

    speed: Annotated[float, Field(ge=REPLAY_SPEED_BOUNDS[0], le=REPLAY_SPEED_BOUNDS[1], allow_inf_nan=False)] = 1.0
    stiffness_n_per_m: vec3_body(*GAIN_BOUNDS["stiffness_n_per_m"]) | None = None  # type: ignore[valid-type]


@router.post("/teach/start", response_model=TeachIdOut, responses=WRITE)
def teach_start(body: TeachStartBody, teach: TeachDep, _owner: Holder) -> TeachIdOut:
    """Start teaching: the hand positions the loop reports are recorded until ``/api/teach/stop``."""
    return TeachIdOut(id=checked(lambda: teach.teacher.start(body.name)))


@router.post("/teach/stop", response_model=PathOut, responses={**WRITE, **errors(507)})
def teach_stop(teach: TeachDep, _owner: Holder) -> PathOut:
    """Stop teaching and save the path; 507 when the disk cannot take it (the path is kept: stop again to save)."""
    info = teach.teacher.stop()
    return PathOut(id=info.id, name=info.name, duration_s=info.duration_s, samples=info.samples)


@router.get("/teach", response_model=list[PathOut], responses=READ, dependencies=[Reader])
def teach_list(teach: TeachDep) -> list[PathOut]:
    return [PathOut(id=i.id, name=i.name, duration_s=i.duration_s, samples=i.samples) for i in teach.paths()]


@router.get(
    "/teach/{path_id:teach_id}", response_model=PathDetailOut, responses={**READ, **errors(404)}, dependencies=[Reader]
)
def teach_get(path_id: PathId, teach: TeachDep) -> PathDetailOut:
    p = teach.path(path_id)
    i = p.info
    return PathDetailOut(
        id=i.id,
        name=i.name,
        duration_s=i.duration_s,
        samples=i.samples,
        t_s=p.t_s.tolist(),
        position_m=p.position_m.tolist(),
    )


@router.delete("/teach/{path_id:teach_id}", response_model=Ok, responses={**WRITE, **errors(404)})
def teach_delete(path_id: PathId, teach: TeachDep, _owner: Holder) -> Ok:
    if not teach.store.delete(path_id):
        raise NotAvailable(f"no taught path {path_id!r}")
    return Ok()


@router.post("/teach/{path_id:teach_id}/replay", responses=REPLAY)
def teach_replay(path_id: PathId, body: ReplayBody, hub: HubDep, teach: TeachDep, owner: Holder) -> Response:
    """Approach the path's start, then move the admittance anchor along it (state ``mode: "replay"``)."""
    k = tuple(body.stiffness_n_per_m) if body.stiffness_n_per_m is not None else None
    checked(lambda: teach.start_replay(owner, path_id, body.speed, k))  # type: ignore[arg-type]
    return state_response(hub)


@router.post("/replay/stop", responses={**STATE, **WRITE})
def replay_stop(hub: HubDep, teach: TeachDep, owner: Holder) -> Response:
    """End the running replay (none running: nothing changes); the arm holds where its set-point is."""
    teach.end_replay(owner)
    return state_response(hub)
