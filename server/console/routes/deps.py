"""Dependencies of the REST routers: the hub and recordings of the served runtime, and the checks.

``Operator``: the operator token (401 missing or wrong; 403 for the viewer token; 429 for an address with too many wrong
tokens, ``server.console.access``): every write route has it, the one mark of a write; ``Reader``: read access
(the viewer's or the operator's token with ``read_requires_token``); ``Holder``: the token and the control lease
(409 naming the holder), whose owner name it returns. FastAPI caches a dependency within a request, so each check
runs once per request however many parameters depend on it. ``run_command`` waits for the loop and answers with
the state after it.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Annotated, Any, Protocol

from fastapi import Depends, Header, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response

from controller.commands import Command
from server.console.access import Access
from server.console.audit import API
from server.console.auth import bearer_token
from server.console.hub import Hub
from server.console.schemas import Error
from server.console.seams import ControlProcessStatus, RecordingStore, wait_applied
from server.console.teach_service import TeachService
from server.errors import PortError, Refused
from server.formats.state import StateOut
from server.settings import Settings


class Served(Protocol):
    """What the app serves: the hub and the recordings (``server.inprocess.Runtime`` in-process)."""

    @property
    def hub(self) -> Hub: ...

    @property
    def recordings(self) -> RecordingStore: ...

    @property
    def settings(self) -> Settings:
        """What it was served with (the app reads its limits: ``max_body_bytes``, ``max_viewers``)."""
        ...

    @property
    def teach(self) -> TeachService:
        """Teach and replay (``server.console.teach_service``)."""
        ...

    def serving(self) -> Coroutine[Any, Any, None] | None:
        """A coroutine the app runs on its event loop while it serves (the console process's heartbeat), or None."""
        ...

    def process_status(self) -> ControlProcessStatus:
        """The process that runs the loop (this one, in-process): pid, whether it ticks, its last tick."""
        ...


def served(request: Request) -> Served:
    return request.app.state.runtime  # type: ignore[no-any-return]


ServedDep = Annotated[Served, Depends(served)]


def hub(request: Request) -> Hub:
    return served(request).hub


def recordings(request: Request) -> RecordingStore:
    return served(request).recordings


def teach(request: Request) -> TeachService:
    return served(request).teach


HubDep = Annotated[Hub, Depends(hub)]
RecordingsDep = Annotated[RecordingStore, Depends(recordings)]
TeachDep = Annotated[TeachService, Depends(teach)]


def token(authorization: Annotated[str | None, Header(description="Bearer <operator token>")] = None) -> str | None:
    return bearer_token(authorization)


TokenDep = Annotated[str | None, Depends(token)]


def _audited(request: Request, h: Hub, check: Callable[[], str | None]) -> str | None:
    """``check()``; a refusal is audited as a refused command (the route as its kind, owner "api"), then raised."""
    try:
        return check()
    except PortError as exc:
        h.audit.refused(f"{request.method} {request.url.path}", API, str(exc.args[0]) if exc.args else "refused")
        raise


def access(request: Request) -> Access:
    return request.app.state.access  # type: ignore[no-any-return]


AccessDep = Annotated[Access, Depends(access)]


def client_address(request: Request) -> str:
    """The address the request came from, as uvicorn reports it (the connection's peer; ``X-Forwarded-For`` only
    from 127.0.0.1, a proxy on this machine)."""
    return request.client.host if request.client is not None else "unknown"


def _kind(request: Request) -> str:
    return f"{request.method} {request.url.path}"


def operator(request: Request, h: HubDep, a: AccessDep, tok: TokenDep) -> str | None:
    """The operator token, checked (401 missing or wrong, 403 the viewer's, 429 too many wrong ones)."""
    kind = _kind(request)
    _audited(request, h, lambda: a.write(tok, client_address(request), kind, lambda: h.check_token(tok)))
    return tok


def reader(request: Request, a: AccessDep, tok: TokenDep) -> None:
    """Read access: open unless ``read_requires_token``; then the viewer's or the operator's token."""
    a.read(tok, client_address(request), _kind(request))


def lease(
    x_control_lease: Annotated[str | None, Header(description="the lease from POST /api/control/acquire")] = None,
) -> str | None:
    return x_control_lease


LeaseDep = Annotated[str | None, Depends(lease)]
Operator = Annotated[str | None, Depends(operator)]


def holder(request: Request, h: HubDep, _token: Operator, the_lease: LeaseDep) -> str:
    """The token, then the lease (refreshing its timer); the holder's name."""
    owner = _audited(request, h, lambda: h.check_lease(the_lease))
    assert owner is not None
    return owner


Holder = Annotated[str, Depends(holder)]
Reader = Depends(reader)


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {c: {"model": Error} for c in codes}


READ = errors(401, 403, 429)
WRITE = errors(400, 401, 403, 409, 429)  # 400: a body that is not JSON at all
STATE: dict[int | str, dict[str, Any]] = {200: {"model": StateOut}}


def field_error(exc: ValueError, where: str = "body") -> RequestValidationError:
    """A 422 in FastAPI's own shape, naming the field (our ValueErrors start with the parameter name)."""
    msg = str(exc)
    field = msg.split(" ", 1)[0].strip(":")
    return RequestValidationError([{"loc": (where, field), "msg": msg, "type": "value_error", "input": None}])


def state_response(h: Hub) -> Response:
    """The latest state (waits up to 2 s for the first tick; 409 when there is none)."""
    snap = h.latest()
    if snap is None:
        snap = h.wait_tick(0, timeout_s=2.0)
    if snap is None:
        raise Refused("no state yet: the control loop has not ticked")
    return Response(h.state_json(snap), media_type="application/json")


def make_command(make: Callable[[], Command]) -> Command:
    """Build a command value; its ValueError becomes a 422 naming the field."""
    try:
        return make()
    except ValueError as exc:
        raise field_error(exc) from None


def run_command(h: Hub, owner: str, command: Command) -> None:
    """Dispatch an already checked command and wait until the loop applied it (409 with its reason)."""
    wait_applied(h.dispatch(command, owner))


def command_then_state(h: Hub, owner: str, command: Command) -> Response:
    """``run_command``, then the state of a tick after it."""
    run_command(h, owner, command)
    after = h.latest()
    h.wait_tick(after.tick if after else 0, timeout_s=1.0)
    return state_response(h)
