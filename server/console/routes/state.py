"""Reading: ``GET /api/health``, ``/api/config``, ``/api/state``, ``/api/control``."""

from __future__ import annotations

import os

from fastapi import APIRouter, Request
from fastapi.responses import Response

from server.console.config import served_config
from server.console.routes.deps import READ, STATE, HubDep, Reader, ServedDep, errors, state_response
from server.console.schemas import ConfigOut, ControlHealth, Health
from server.formats.state import ControlOut

router = APIRouter(prefix="/api")


@router.get("/health", response_model=Health)
def health(request: Request, hub: HubDep, served: ServedDep) -> Health:
    """The processes, and ``loop_lag_ms``: how late the console's event loop ran at worst over the last 10 s."""
    proc = served.process_status()
    return Health(
        status="control_lost" if proc.ticks and not proc.alive else "ok" if proc.ticks else "starting",
        backend=hub.backend,
        ticks=proc.ticks,
        control=ControlHealth(pid=proc.pid, alive=proc.alive, ticks=proc.ticks),
        console_pid=os.getpid(),
        pages_resynced=hub.pages_resynced,
        loop_lag_ms=request.app.state.lag.max_ms(),
        tls=request.url.scheme == "https",
    )


@router.get("/config", response_model=ConfigOut, responses=READ, dependencies=[Reader])
def config(hub: HubDep) -> ConfigOut:
    return served_config(hub)


@router.get("/state", responses={**STATE, **READ, **errors(409)}, dependencies=[Reader])
def state(hub: HubDep) -> Response:
    return state_response(hub)


@router.get("/control", response_model=ControlOut, responses=READ, dependencies=[Reader])
def control(hub: HubDep) -> ControlOut:
    st = hub.control_status()
    return ControlOut(held=st.held, owner=st.owner)
