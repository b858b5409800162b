"""The arm: ``PUT /api/mode``, ``PUT /api/gains``, ``POST /api/enable|disable|stop|reset``.

Each answers with the state of a tick after the loop applied the command, or 409 with the loop's reason.
STOP needs the operator token but not the control lease: nobody must take control first to stop the arm.
"""

from __future__ import annotations

from collections.abc import Callable

from fastapi import APIRouter
from fastapi.responses import Response

from controller.commands import ARM_ACTIONS, ArmAction, ArmCommand
from controller.types import ControlRequest
from server.console.routes.deps import (
    STATE,
    WRITE,
    Holder,
    HubDep,
    LeaseDep,
    Operator,
    command_then_state,
    make_command,
)
from server.console.schemas import GainsBody, ModeBody

router = APIRouter(prefix="/api")
RESPONSES = {**STATE, **WRITE}


@router.put("/mode", responses=RESPONSES)
def put_mode(body: ModeBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, make_command(lambda: ControlRequest(mode=body.to_command())))


@router.put("/gains", responses=RESPONSES, description="Any of the gains; merged onto those in force by the loop.")
def put_gains(body: GainsBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, make_command(lambda: ControlRequest(gains_change=body.to_change())))


DESCRIPTIONS: dict[ArmAction, str] = {
    "enable": "Power on and hold the current pose (409 while stopped or faulted).",
    "disable": "Hold the pose (brakes) and stop following set-points.",
    "stop": "Quick stop, latched until reset. Needs the operator token but not the control lease.",
    "reset": "Clear faults and the stop latch; never enables.",
}
assert tuple(DESCRIPTIONS) == ARM_ACTIONS


def _action(name: ArmAction) -> Callable[..., Response]:
    command = ArmCommand(name)
    if name == "stop":

        def post_stop(hub: HubDep, _token: Operator, lease: LeaseDep) -> Response:
            return command_then_state(hub, hub.stopper(lease), command)

        return post_stop

    def handler(hub: HubDep, owner: Holder) -> Response:
        return command_then_state(hub, owner, command)

    handler.__name__ = f"post_{name}"
    return handler


for _name, _text in DESCRIPTIONS.items():
    router.post(f"/{_name}", responses=RESPONSES, description=_text)(_action(_name))
