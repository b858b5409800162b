"""The FastAPI app: REST under ``/api`` (the routers of ``server.console.routes``) and the telemetry
WebSocket ``/api/ws``.

``create_app(runtime)`` serves an existing runtime (anything with ``hub``, ``recordings`` and ``teach``:
``server.console.routes.deps.Served``; whoever built it owns its lifecycle: the console process, or
``server.inprocess`` for tests).
Every handler goes through the hub: token (401 missing or wrong, 403 the viewer's), lease (409 naming the holder),
validation (422 naming the field), the loop's refusal (409 with its reason); token and lease are checked once per
request by the routers' dependencies (``server.console.routes.deps``). Before any of that, a body over the settings'
``max_body_bytes`` is a 413 (``server.console.limits.BodyLimit``); the telemetry WebSockets are capped at
``max_viewers``; the event loop's lag is measured while it serves (``server.console.lag``, ``/api/health``).
Roles and failed tokens: ``server.console.access`` (``app.state.access``), the page behind a session when it is
served here and reads need a token: ``server.console.page_gate``; headers on every response, CORS only for
the settings' ``cors_origins``, and the client's address in the audit trail: ``server.console.headers``.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
from collections.abc import AsyncIterator
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.routing import Match

from server.console.access import Access
from server.console.headers import CORS_OPTIONS, ClientAddress, Hygiene
from server.console.lag import LoopLag
from server.console.limits import BodyLimit, ViewerLimit
from server.console.page_gate import PageGate
from server.console.routes import arm, collision, control, fixtures, payload, recordings, sim, state, teach
from server.console.routes.deps import Served
from server.console.shared_state import SharedState
from server.console.ws import router as ws_router
from server.errors import PortError
from server.formats.state import json_safe


def create_app(runtime: Served) -> FastAPI:
    """The app over ``runtime`` (not owned: started and shut down by whoever built it)."""

    lag = LoopLag()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        work = runtime.serving()
        tasks = [asyncio.create_task(lag.run())]
        tasks += [asyncio.create_task(work)] if work is not None else []
        await asyncio.to_thread(warm_routes, app)  # before the port opens; the heartbeat beats meanwhile
        # Everything built so far lives as long as the app: out of the collector's sight, so that a full collection
        # (0.3 s with the console's imports, the page and the routes, more under load) never holds the event loop.
        gc.freeze()
        try:
            yield
        finally:
            for task in tasks:
                task.cancel()

    app = FastAPI(title="WorkPartner compliance console", version="0.1.0", lifespan=lifespan)
    app.state.runtime = runtime
    app.state.lag = lag
    app.state.shared_state = SharedState(runtime.hub)
    app.state.access = access_of(runtime)
    app.add_middleware(PageGate, access=app.state.access)  # inside the body cap: it reads the login form
    app.add_middleware(BodyLimit, max_bytes=runtime.settings.max_body_bytes)
    app.add_middleware(ViewerLimit, max_viewers=runtime.settings.max_viewers)
    if runtime.settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(runtime.settings.cors_origins), **CORS_OPTIONS)
    app.add_middleware(ClientAddress)
    app.add_middleware(Hygiene)  # outermost of ours: every answer has its headers, a 413 or a 429 too
    _add_error_handlers(app)
    for module in (state, control, arm, payload, sim, recordings, teach, fixtures, collision):
        app.include_router(module.router)
    app.include_router(ws_router)
    return app


def access_of(runtime: Served) -> Access:
    """The role checks of ``runtime``: its hub's operator token, the settings' viewer token and limits."""
    s, hub = runtime.settings, runtime.hub
    viewer = s.viewer_token.get_secret_value() if s.viewer_token is not None else None
    return Access(
        hub.check_token,
        hub.audit,
        viewer_token=viewer,
        reads_need_token=hub.read_requires_token,
        failures_per_min=s.auth_failures_per_min,
    )


def warm_routes(app: FastAPI) -> None:
    """Make FastAPI build what it builds at a route's first match (each route's dependencies and models: 0.3 s
    here, seconds under load): done on the event loop by the first request, it held the loop long enough for the
    control process to miss the console's heartbeat and stop the arm. Starlette's middleware stack too."""
    if app.middleware_stack is None:
        app.middleware_stack = app.build_middleware_stack()
    for kind in ("http", "websocket"):
        scope: dict[str, Any] = {"type": kind, "path": "/", "method": "GET", "headers": [], "query_string": b""}
        scope["root_path"] = ""
        for route in app.router.routes:
            route.matches(dict(scope))


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, and a NaN in it would turn the 422 into a 500.
        return JSONResponse({"detail": json_safe(jsonable_encoder(exc.errors()))}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # Starlette's Allow names only the first route of the path: list them all
            methods: set[str] = set()
            for route in app.router.routes:
                match, _ = route.matches(request.scope)
                if match != Match.NONE:
                    methods |= getattr(route, "methods", None) or set()
            headers["Allow"] = ", ".join(sorted(methods))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(PortError)
    async def port_error(request: Request, exc: PortError) -> JSONResponse:
        detail = str(exc.args[0]) if exc.args else type(exc).__name__
        return JSONResponse({"detail": detail}, status_code=exc.status, headers=getattr(exc, "headers", None))
