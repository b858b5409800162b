"""The FastAPI app: REST under ``/api`` (the routers of ``server.console.routes``) and the telemetry
WebSocket ``/api/ws``.

``create_app(runtime)`` serves an existing runtime (anything with ``hub``, ``recordings`` and ``teach``:
``server.console.routes.deps.Served``; whoever built it owns its lifecycle: the console process, or
``server.inprocess`` for tests).
Every handler goes through the hub: token (401/403), lease (409 naming the holder), validation (422
naming the field), the loop's refusal (409 with its reason); token and lease are checked once per request
by the routers' dependencies (``server.console.routes.deps``).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from server.console.routes import arm, control, fixtures, payload, recordings, sim, state, teach
from server.console.routes.deps import Served
from server.console.ws import router as ws_router
from server.errors import PortError
from server.formats.state import json_safe


def create_app(runtime: Served) -> FastAPI:
    """The app over ``runtime`` (not owned: started and shut down by whoever built it)."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        work = runtime.serving()
        beat = asyncio.create_task(work) if work is not None else None
        try:
            yield
        finally:
            if beat is not None:
                beat.cancel()

    app = FastAPI(title="WorkPartner compliance console", version="0.1.0", lifespan=lifespan)
    app.state.runtime = runtime
    _add_error_handlers(app)
    for module in (state, control, arm, payload, sim, recordings, teach, fixtures):
        app.include_router(module.router)
    app.include_router(ws_router)
    return app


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
        return JSONResponse({"detail": str(exc.args[0]) if exc.args else type(exc).__name__}, status_code=exc.status)
