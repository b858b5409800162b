"""Virtual fixtures and the stability guard: ``GET|PUT /api/fixtures``, ``PUT /api/stability``.

A ``PUT /api/fixtures`` is validated (422 naming the field: ``planes[1].normal``, ``box.max_m``), sent to the
loop as one ``FixturesConfig`` (409 with the loop's reason when the present set-point lies outside the
allowed region: the arm never jumps to meet a fixture), persisted first (``server.formats.fixtures``, the
``settings_dir`` setting): the new file is written and fsynced before the loop is told, and renamed into place once
the loop applied it; then served by ``GET``. A disk that cannot take it: 507 naming the directory and the error,
nothing applied, no temporary file left; the API, the loop and the file always agree.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from controller.commands import StabilitySetting
from server.console.fixtures_apply import put_fixtures as put_fixtures_of
from server.console.routes.deps import (
    READ,
    STATE,
    WRITE,
    Holder,
    HubDep,
    Reader,
    command_then_state,
    errors,
    make_command,
)
from server.console.schemas import FixturesBody, FixturesOut, StabilityBody
from server.formats.fixtures import NamedFixtures

router = APIRouter(prefix="/api")


def _out(named: NamedFixtures) -> FixturesOut:
    return FixturesOut.model_validate(named.to_json())


@router.get("/fixtures", response_model=FixturesOut, responses=READ, dependencies=[Reader])
def get_fixtures(hub: HubDep) -> FixturesOut:
    """The virtual fixtures in force: keep-out planes (normal into the allowed side) and the keep-in box."""
    return _out(hub.named_fixtures)


@router.put(
    "/fixtures",
    response_model=FixturesOut,
    responses={**WRITE, **errors(507)},
    description="Replace the virtual fixtures (at most 6 keep-out planes, an optional keep-in box), enforced in the"
    " admittance law in every mode. 409 when the present set-point lies outside the allowed region; 507 when the"
    " settings directory cannot persist them (nothing applied).",
)
def put_fixtures(body: FixturesBody, hub: HubDep, owner: Holder) -> FixturesOut:
    command = make_command(body.to_command)
    named = NamedFixtures(command, tuple(p.name for p in body.planes))  # type: ignore[arg-type]
    put_fixtures_of(hub, owner, named)  # the file, the loop and the hub's copy in one order (module doc there)
    return _out(named)


@router.put(
    "/stability",
    responses={**STATE, **WRITE},
    description="Turn the stability guard on or off (default on); off drops its damping scale to 1 at once.",
)
def put_stability(body: StabilityBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, StabilitySetting(body.enabled))
