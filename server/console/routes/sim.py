"""The simulated world: ``PUT /api/sim/payload``, ``/external_force`` (on the hand or a link), ``/wall``, ``/obstacle``
(404 on the real arm), and on
``can-sim`` ``/drive_fault`` (404 elsewhere): a fault of one emulated drive, so the console's fault handling can be
rehearsed end to end.

The loop applies each value at the start of its next tick; the answer comes after it did. A drive fault travels the
same way (``hardware.world.DriveFault`` through the command service to the control process, whose world target
hands it to the drive emulator): the driver latches the fault it causes (``emcy``, ``reboot``, ``heartbeat_lost``,
naming the node), the arm stops, reset recovers, nothing re-enables by itself.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from pydantic import Field

from hardware.world import LINK_NAMES, DriveFault, DriveFaultKind
from server.console.routes.deps import WRITE, Holder, HubDep, errors, field_error, make_command, run_command
from server.console.schemas import Body, ExternalForceBody, ObstacleBody, Ok, PayloadBody, WallBody
from server.errors import NotAvailable

#: The backend whose drives are emulated (and may be faulted on purpose).
EMULATED_DRIVES = "can-sim"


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


@router.put("/external_force", response_model=Ok, responses=RESPONSES)  # 422: FastAPI's own shape
def sim_force(body: ExternalForceBody, hub: HubDep, owner: Holder) -> Ok:
    """A push on the hand, or on ``link`` (``link1``..the arm's last; 422 beyond it) at ``point_m`` in its frame."""
    joints = hub.arm.nq
    if body.link is not None and LINK_NAMES.index(body.link) >= joints:
        names = ", ".join(LINK_NAMES[:joints])
        raise field_error(ValueError(f"link must be one of this arm's links {names}, got {body.link!r}"))
    snap = hub.latest()
    run_command(hub, owner, make_command(lambda: body.to_world(snap.t_s if snap else 0.0)))
    return Ok()


@router.put("/wall", response_model=Ok, responses=RESPONSES)
def sim_wall(body: WallBody, hub: HubDep, owner: Holder) -> Ok:
    run_command(hub, owner, make_command(body.to_world))
    return Ok()


@router.put("/obstacle", response_model=Ok, responses=RESPONSES)
def sim_obstacle(body: ObstacleBody, hub: HubDep, owner: Holder) -> Ok:
    """A fixed sphere or plane that any link of the arm may run into (``enabled`` false: none)."""
    run_command(hub, owner, make_command(body.to_world))
    return Ok()


class DriveFaultBody(Body):
    """node: the drive's CANopen node id (1..the arm's joints); kind: emcy, reboot or heartbeat_loss."""

    node: Annotated[int, Field(ge=1, le=127)]
    kind: DriveFaultKind


def emulated(hub: HubDep) -> None:
    """404 without emulated drives (before the token, like the other simulated-world routes)."""
    if hub.backend != EMULATED_DRIVES:
        raise NotAvailable(f"no emulated drives on the {hub.backend!r} backend (only on {EMULATED_DRIVES!r})")


@router.put("/drive_fault", response_model=Ok, responses=RESPONSES, dependencies=[Depends(emulated)])
def sim_drive_fault(body: DriveFaultBody, hub: HubDep, owner: Holder) -> Ok:
    """Fault one emulated drive: the loop latches the fault naming the node and stops the arm; reset recovers."""
    joints = hub.arm.nq
    if body.node > joints:
        raise field_error(ValueError(f"node must be one of the drives 1-{joints}, got {body.node}"))
    run_command(hub, owner, make_command(lambda: DriveFault(body.node, body.kind)))
    return Ok()
