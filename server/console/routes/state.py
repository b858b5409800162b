"""Reading: ``GET /api/health``, ``/api/config``, ``/api/state``, ``/api/control``."""

from __future__ import annotations

import os

from fastapi import APIRouter
from fastapi.responses import Response

from controller.modes import PRESETS
from controller.types import GAIN_BOUNDS, MAX_TARGET_FORCE_N
from hardware.world import MAX_EXTERNAL_FORCE_N
from server.console.routes.deps import READ, STATE, HubDep, Reader, ServedDep, errors, state_response
from server.console.schemas import ConfigOut, ControlHealth, ControlOut, Health, JointOut, gains_dict

router = APIRouter(prefix="/api")


@router.get("/health", response_model=Health)
def health(hub: HubDep, served: ServedDep) -> Health:
    proc = served.process_status()
    return Health(
        status="control_lost" if proc.ticks and not proc.alive else "ok" if proc.ticks else "starting",
        backend=hub.backend,
        ticks=proc.ticks,
        control=ControlHealth(pid=proc.pid, alive=proc.alive, ticks=proc.ticks),
        console_pid=os.getpid(),
    )


@router.get("/config", response_model=ConfigOut, responses=READ, dependencies=[Reader])
def config(hub: HubDep) -> ConfigOut:
    desc = hub.arm.description
    return ConfigOut(
        backend=hub.backend,
        simulated=hub.simulated,
        arm=desc.name,
        rate_hz=hub.rate_hz,
        joints=[
            JointOut(name=j.name, q_min_rad=j.q_min_rad, q_max_rad=j.q_max_rad, max_speed_rad_s=j.max_speed_rad_s)
            for j in desc.joints
        ],
        task_axes=list(desc.task_axes),
        modes={m: gains_dict(g) for m, g in PRESETS.items()},  # type: ignore[misc]
        gain_bounds={k: list(v) for k, v in GAIN_BOUNDS.items()},
        max_target_force_n=MAX_TARGET_FORCE_N,
        max_external_force_n=MAX_EXTERNAL_FORCE_N,
        lease_timeout_s=hub.lock.timeout_s,
        read_requires_token=hub.read_requires_token,
    )


@router.get("/state", responses={**STATE, **READ, **errors(409)}, dependencies=[Reader])
def state(hub: HubDep) -> Response:
    return state_response(hub)


@router.get("/control", response_model=ControlOut, responses=READ, dependencies=[Reader])
def control(hub: HubDep) -> ControlOut:
    st = hub.control_status()
    return ControlOut(held=st.held, owner=st.owner)
