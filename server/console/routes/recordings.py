"""Recordings: ``POST /api/recordings`` (start; 507 at once, naming the directory, when the disk cannot hold one),
``POST /api/recordings/{id}/stop``, ``GET /api/recordings`` (each one's ``state``: running, stopped or failed with
its ``reason``), ``GET /api/recordings/{id}.mcap`` and ``.csv`` (a finished one)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import FileResponse

from server.console.routes.deps import READ, WRITE, Holder, Reader, RecordingsDep, errors, field_error
from server.console.schemas import RecordingBody
from server.errors import LockConflict, NotAvailable
from server.formats.recording import RecordingInfo

router = APIRouter(prefix="/api/recordings")
RecId = Annotated[str, Path(pattern=r"^[A-Za-z0-9_-]{1,100}$")]
FILE = {200: {"content": {"application/octet-stream": {}}}, **READ, **errors(404)}


def _out(info: RecordingInfo | None, rec_id: str) -> RecordingInfo:
    if info is None:
        raise NotAvailable(f"no recording {rec_id!r}")
    return info


@router.post("", response_model=RecordingInfo, responses={**WRITE, **errors(507)})
def start_recording(recs: RecordingsDep, _owner: Holder, body: RecordingBody | None = None) -> RecordingInfo:
    try:
        info = recs.start(body.name if body else None)
    except ValueError as exc:
        raise field_error(exc) from None
    return _out(info, info.id)


@router.post("/{rec_id}/stop", response_model=RecordingInfo, responses={**WRITE, **errors(404)})
def stop_recording(rec_id: RecId, recs: RecordingsDep, _owner: Holder) -> RecordingInfo:
    return _out(recs.stop(rec_id), rec_id)


@router.get("", response_model=list[RecordingInfo], responses=READ, dependencies=[Reader])
def list_recordings(recs: RecordingsDep) -> list[RecordingInfo]:
    return recs.list()


@router.get("/{rec_id}.mcap", response_class=FileResponse, responses=FILE, dependencies=[Reader])
def get_mcap(rec_id: RecId, recs: RecordingsDep) -> FileResponse:
    path = recs.mcap_path(rec_id)
    if path is None:
        raise NotAvailable(f"no recording {rec_id!r}")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.get("/{rec_id}.csv", response_class=FileResponse, responses={**FILE, **errors(409)}, dependencies=[Reader])
def get_csv(rec_id: RecId, recs: RecordingsDep) -> FileResponse:
    info = recs.get(rec_id)
    if info is not None and info.running:
        raise LockConflict(f"recording {rec_id!r} is still running: stop it first")
    path = recs.csv_path(rec_id)
    if path is None:
        raise NotAvailable(f"no recording {rec_id!r}")
    return FileResponse(path, media_type="text/csv", filename=path.name)
