"""The payload and the wrist sensor: ``POST /api/payload/identify``, ``PUT /api/payload``, ``POST /api/ft/rebias``.

The payload is a ``PayloadConfig`` through the loop (it crosses to the control process like every command):
both force estimates take its weight out, and ``enable`` is refused (409 naming both masses) while the wrist
sensor measures a mass more than ``payload_tolerance_kg`` from it. A re-bias is a ``SensorRebias``: the
sensor re-tares at the present pose and the controller re-anchors, so the set-point does not move.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from controller.commands import PayloadConfig, SensorRebias
from hardware.world import MAX_PAYLOAD_KG
from server.console.payload import held_mass, watch_still
from server.console.routes.deps import STATE, WRITE, Holder, HubDep, command_then_state, make_command, run_command
from server.console.schemas import PayloadConfigBody, PayloadOut
from server.errors import Refused

router = APIRouter(prefix="/api")


@router.post(
    "/payload/identify",
    response_model=PayloadOut,
    responses=WRITE,
    description="Watch the arm hold still ~0.5 s, estimate the held mass from the wrist sensor and from the currents,"
    " and store it (the sensor's where there is one) as the payload. 409 unless enabled and still.",
)
def identify_payload(hub: HubDep, owner: Holder) -> PayloadOut:
    est = held_mass(hub, watch_still(hub))
    mass = est.sensor_kg if est.sensor_kg is not None else est.current_kg
    stored = min(max(mass, 0.0), MAX_PAYLOAD_KG)
    run_command(hub, owner, PayloadConfig(stored))
    return PayloadOut(
        mass_kg=stored,
        sensor_mass_kg=est.sensor_kg,
        current_mass_kg=est.current_kg,
        current_uncertainty_kg=est.current_uncertainty_kg,
        samples=est.samples,
        duration_s=est.duration_s,
    )


@router.put("/payload", responses={**STATE, **WRITE}, description="Set the payload at the hand by hand [kg].")
def put_payload(body: PayloadConfigBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, make_command(lambda: PayloadConfig(body.mass_kg)))


@router.post(
    "/ft/rebias",
    responses={**STATE, **WRITE},
    description="Re-tare the wrist F/T sensor at the present pose; the set-point does not move. 409 without a sensor.",
)
def rebias(hub: HubDep, owner: Holder) -> Response:
    snap = hub.latest() or hub.wait_tick(0, 2.0)
    if snap is None or snap.arm.wrench is None:
        raise Refused("no wrist force/torque sensor on this arm to re-bias")
    return command_then_state(hub, owner, SensorRebias())
