"""Virtual fixtures and the stability guard: ``GET|PUT /api/fixtures``, ``PUT /api/stability``.

A ``PUT /api/fixtures`` is validated (422 naming the field: ``planes[1].normal``, ``box.max_m``), sent to the
loop as one ``FixturesConfig`` (409 with the loop's reason when the present set-point lies outside the
allowed region: the arm never jumps to meet a fixture), and only then persisted
(``server.fixtures_store``, the ``settings_dir`` setting) and served by ``GET``.
"""

from __future__ import annotations

import threading

from fastapi import APIRouter, Request
from fastapi.responses import Response

from controller.types import StabilitySetting
from server import fixtures_store
from server.fixtures_store import NamedFixtures
from server.routes.deps import READ, STATE, WRITE, Holder, HubDep, Reader, command_then_state, make_command, run_command
from server.schemas import FixturesBody, FixturesOut, StabilityBody

router = APIRouter(prefix="/api")
_LOCK = threading.Lock()


class FixtureState:
    """The fixtures in force as the console knows them (names included) and where they persist."""

    def __init__(self, request: Request) -> None:
        settings = getattr(request.app.state.runtime, "settings", None)
        self.directory = None if settings is None else settings.settings_dir
        self.fixtures = fixtures_store.load(self.directory) or NamedFixtures()


def _state(request: Request) -> FixtureState:
    with _LOCK:
        held = getattr(request.app.state, "fixtures", None)
        if held is None:
            held = request.app.state.fixtures = FixtureState(request)
        return held  # type: ignore[no-any-return]


def _out(named: NamedFixtures) -> FixturesOut:
    return FixturesOut.model_validate(named.to_json())


@router.get("/fixtures", response_model=FixturesOut, responses=READ, dependencies=[Reader])
def get_fixtures(request: Request) -> FixturesOut:
    """The virtual fixtures in force: keep-out planes (normal into the allowed side) and the keep-in box."""
    return _out(_state(request).fixtures)


@router.put(
    "/fixtures",
    response_model=FixturesOut,
    responses=WRITE,
    description="Replace the virtual fixtures (at most 6 keep-out planes, an optional keep-in box), enforced in the"
    " admittance law in every mode. 409 when the present set-point lies outside the allowed region.",
)
def put_fixtures(body: FixturesBody, request: Request, hub: HubDep, owner: Holder) -> FixturesOut:
    command = make_command(body.to_command)
    named = NamedFixtures(command, tuple(p.name for p in body.planes))  # type: ignore[arg-type]
    held = _state(request)
    with _LOCK:
        run_command(hub, owner, command)
        fixtures_store.save(held.directory, named)
        held.fixtures = named
    return _out(named)


@router.put(
    "/stability",
    responses={**STATE, **WRITE},
    description="Turn the stability guard on or off (default on); off drops its damping scale to 1 at once.",
)
def put_stability(body: StabilityBody, hub: HubDep, owner: Holder) -> Response:
    return command_then_state(hub, owner, StabilitySetting(body.enabled))
