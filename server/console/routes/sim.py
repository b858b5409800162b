"""The simulated world: ``PUT /api/sim/payload``, ``/external_force``, ``/wall`` (404 on the real arm).

The loop applies each value at the start of its next tick; the answer comes after it did.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.console.routes.deps import WRITE, Holder, HubDep, errors, make_command, run_command
from server.console.schemas import ExternalForceBody, Ok, PayloadBody, WallBody
from server.errors import NotAvailable


def simulated(hub: HubDep) -> None:
    """First of all: 404 without a simulated world (before the token: nothing to authorise here)."""
    if not hub.simulated:
        raise NotAvailable(f"no simulated world on the {hub.backend!r} backend")


router = APIRouter(prefix="/api/sim", dependencies=[Depends(simulated)])
RESPONSES = {200: {"model": Ok}, **WRITE, **errors(404)}


@router.put("/payload", response_model=Ok, responses=RESPONSES)
def sim_payload(body: PayloadBody, hub: HubDep, owner: Holder) -> Ok:
    run_command(hub, owner, make_command(body.to_world))
    return Ok()


@router.put("/external_force", response_model=Ok, responses=RESPONSES)
def sim_force(body: ExternalForceBody, hub: HubDep, owner: Holder) -> Ok:
    snap = hub.latest()
    run_command(hub, owner, make_command(lambda: body.to_world(snap.t_s if snap else 0.0)))
    return Ok()


@router.put("/wall", response_model=Ok, responses=RESPONSES)
def sim_wall(body: WallBody, hub: HubDep, owner: Holder) -> Ok:
    run_command(hub, owner, make_command(body.to_world))
    return Ok()
