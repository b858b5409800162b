"""Whole-arm contact detection: ``PUT /api/collision`` (on or off, its reflex, its sensitivity).

The body is checked here (422 naming the field: a sensitivity out of ``SENSITIVITY_BOUNDS`` or not finite, an
unknown reaction), sent to the loop as one ``CollisionSetting`` with the token and the control lease, and answered
with the state of a tick after the loop applied it (its ``collision`` field shows the setting in force). A field left
out keeps the value in force (the latest state's), or the setting's default before the first state. A collision
latches the controller fault ``collision`` (its message names the link and the residual); ``POST /api/reset`` clears
it.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter
from fastapi.responses import Response
from pydantic import Field

from controller.collision_values import SENSITIVITY_BOUNDS, CollisionReaction, CollisionSetting
from server.console.hub import Hub
from server.console.routes.deps import STATE, WRITE, Holder, HubDep, command_then_state, make_command
from server.console.schemas import Body

router = APIRouter(prefix="/api")


class CollisionBody(Body):
    """Contact detection on or off; ``reaction`` ``stop`` (latch the fault ``collision``) or ``retract`` (back the
    set-point off 10 mm first); ``sensitivity`` within ``SENSITIVITY_BOUNDS`` (higher: lower thresholds; 1: the
    default margin). A field left out keeps the value in force."""

    enabled: bool | None = None
    reaction: CollisionReaction | None = None
    sensitivity: (
        Annotated[float, Field(ge=SENSITIVITY_BOUNDS[0], le=SENSITIVITY_BOUNDS[1], allow_inf_nan=False)] | None
    ) = None

    def to_command(self, now: CollisionSetting) -> CollisionSetting:
        """The setting to send: this body's fields over ``now`` (the one in force)."""
        return CollisionSetting(
            now.enabled if self.enabled is None else self.enabled,
            now.reaction if self.reaction is None else self.reaction,
            now.sensitivity if self.sensitivity is None else self.sensitivity,
        )


def setting_in_force(hub: Hub) -> CollisionSetting:
    """The setting the latest state shows (the defaults before the first state, or without a detector)."""
    snap = hub.latest()
    c = None if snap is None else snap.step.collision
    return CollisionSetting() if c is None else CollisionSetting(c.enabled, c.reaction, c.sensitivity)


@router.put(
    "/collision",
    responses={**STATE, **WRITE},
    description="Whole-arm contact detection from the external joint torques: on or off (default on), its reflex"
    " (stop: latch the fault `collision`; retract: back the set-point off 10 mm along the residual, then latch) and"
    f" its sensitivity ({SENSITIVITY_BOUNDS[0]:g}-{SENSITIVITY_BOUNDS[1]:g}; higher: lower thresholds). A field"
    " left out keeps the value in force.",
)
def put_collision(body: CollisionBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, make_command(lambda: body.to_command(setting_in_force(hub))))
