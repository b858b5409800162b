"""The FastAPI app: REST under ``/api`` and the telemetry WebSocket ``/api/ws``.

``create_app(runtime)`` serves an existing ``Runtime`` (``wpconsole serve`` owns its lifecycle);
``create_app(settings=...)`` builds, starts and shuts one down in the app's lifespan (tests, schemathesis).
Every handler goes through the hub: token (401/403), lease (409 naming the holder), validation (422
naming the field), the loop's refusal (409 with its reason).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any

from fastapi import FastAPI, Header, Path, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from controller.modes import PRESETS
from controller.types import GAIN_BOUNDS, MAX_TARGET_FORCE_N, ArmCommand, Command, ControlRequest
from hardware.world import MAX_EXTERNAL_FORCE_N
from server.auth import bearer_token
from server.errors import LockConflict, NotAvailable, PortError, Refused
from server.runtime import Runtime, build_runtime
from server.schemas import (
    AcquireBody,
    ConfigOut,
    ControlOut,
    Error,
    ExternalForceBody,
    GainsBody,
    Health,
    JointOut,
    LeaseOut,
    ModeBody,
    Ok,
    PayloadBody,
    RecordingBody,
    RecordingOut,
    StateOut,
    WallBody,
    gains_dict,
)
from server.settings import Settings

Auth = Annotated[str | None, Header(description="Bearer <operator token>")]
Lease = Annotated[str | None, Header(description="the lease from POST /api/control/acquire")]
RecId = Annotated[str, Path(pattern=r"^[A-Za-z0-9_-]{1,100}$")]


def _err(*codes: int) -> dict[int | str, dict[str, Any]]:
    return {c: {"model": Error} for c in codes}


READ = _err(401, 403)
WRITE = _err(400, 401, 403, 409)  # 400: a body that is not JSON at all
STATE: dict[int | str, dict[str, Any]] = {200: {"model": StateOut}}


def _field_error(exc: ValueError, where: str = "body") -> RequestValidationError:
    """A 422 in FastAPI's own shape, naming the field (our ValueErrors start with the parameter name)."""
    msg = str(exc)
    field = msg.split(" ", 1)[0].strip(":")
    return RequestValidationError([{"loc": (where, field), "msg": msg, "type": "value_error", "input": None}])


def _json_safe(value: Any) -> Any:
    """``value`` with non-finite floats replaced by their text (NaN, inf are not JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def create_app(runtime: Runtime | None = None, settings: Settings | None = None) -> FastAPI:
    """The app over ``runtime`` (not owned), or over a runtime built from ``settings`` in the lifespan."""
    holder: dict[str, Runtime] = {}
    if runtime is not None:
        holder["rt"] = runtime

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if runtime is not None:
            yield
            return
        rt = build_runtime(settings or Settings())
        rt.start()
        holder["rt"] = rt
        app.state.runtime = rt
        try:
            yield
        finally:
            rt.shutdown()

    app = FastAPI(title="WorkPartner compliance console", version="0.1.0", lifespan=lifespan)
    if runtime is not None:
        app.state.runtime = runtime

    def rt() -> Runtime:
        return holder["rt"]

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, and a NaN in it would turn the 422 into a 500.
        return JSONResponse({"detail": _json_safe(jsonable_encoder(exc.errors()))}, status_code=422)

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

    def state_response() -> Response:
        hub = rt().hub
        snap = hub.latest()
        if snap is None:
            snap = hub.wait_tick(0, timeout_s=2.0)
        if snap is None:
            raise Refused("no state yet: the control loop has not ticked")
        return Response(hub.state_json(snap), media_type="application/json")

    def apply(
        authorization: str | None, lease: str | None, make: Callable[[], Command], needs_lease: bool = True
    ) -> Response:
        hub = rt().hub
        hub.check_token(bearer_token(authorization))
        if needs_lease:
            hub.lock.check(lease, refresh=False)
        try:
            command = make()
        except ValueError as exc:
            raise _field_error(exc) from None
        hub.apply(bearer_token(authorization), lease, command)
        after = hub.latest()
        hub.wait_tick(after.tick if after else 0, timeout_s=1.0)
        return state_response()

    # --- reading ----------------------------------------------------------------------------------
    @app.get("/api/health", response_model=Health)
    def health() -> Health:
        snap = rt().hub.latest()
        return Health(status="ok" if snap else "starting", backend=rt().hub.backend, ticks=snap.tick if snap else 0)

    @app.get("/api/config", response_model=ConfigOut, responses=READ)
    def config(authorization: Auth = None) -> ConfigOut:
        r = rt()
        r.hub.check_read(bearer_token(authorization))
        desc = r.arm.description
        return ConfigOut(
            backend=r.hub.backend,
            simulated=r.hub.simulated,
            arm=desc.name,
            rate_hz=r.hub.rate_hz,
            joints=[
                JointOut(name=j.name, q_min_rad=j.q_min_rad, q_max_rad=j.q_max_rad, max_speed_rad_s=j.max_speed_rad_s)
                for j in desc.joints
            ],
            task_axes=list(desc.task_axes),
            modes={m: gains_dict(g) for m, g in PRESETS.items()},  # type: ignore[misc]
            gain_bounds={k: list(v) for k, v in GAIN_BOUNDS.items()},
            max_target_force_n=MAX_TARGET_FORCE_N,
            max_external_force_n=MAX_EXTERNAL_FORCE_N,
            lease_timeout_s=r.hub.lock.timeout_s,
            read_requires_token=r.hub.read_requires_token,
        )

    @app.get("/api/state", responses={**STATE, **READ, 409: {"model": Error}})
    def state(authorization: Auth = None) -> Response:
        rt().hub.check_read(bearer_token(authorization))
        return state_response()

    @app.get("/api/control", response_model=ControlOut, responses=READ)
    def control(authorization: Auth = None) -> ControlOut:
        rt().hub.check_read(bearer_token(authorization))
        st = rt().hub.control_status()
        return ControlOut(held=st.held, owner=st.owner)

    # --- the arm ----------------------------------------------------------------------------------
    @app.put("/api/mode", responses={**STATE, **WRITE})
    def put_mode(body: ModeBody, authorization: Auth = None, x_control_lease: Lease = None) -> Response:
        return apply(authorization, x_control_lease, lambda: ControlRequest(mode=body.to_command()))

    @app.put("/api/gains", responses={**STATE, **WRITE})
    def put_gains(body: GainsBody, authorization: Auth = None, x_control_lease: Lease = None) -> Response:
        return apply(authorization, x_control_lease, lambda: ControlRequest(gains_change=body.to_change()))

    def _action(name: str) -> Callable[..., Response]:
        def handler(authorization: Auth = None, x_control_lease: Lease = None) -> Response:
            # STOP needs the operator token but not the lease: nobody must take control first to stop the arm.
            command = ArmCommand(name)  # type: ignore[arg-type]
            return apply(authorization, x_control_lease, lambda: command, needs_lease=name != "stop")

        handler.__name__ = f"post_{name}"
        return handler

    descriptions = {
        "enable": "Power on and hold the current pose (409 while stopped or faulted).",
        "disable": "Hold the pose (brakes) and stop following set-points.",
        "stop": "Quick stop, latched until reset. Needs the operator token but not the control lease.",
        "reset": "Clear faults and the stop latch; never enables.",
    }
    for name, text in descriptions.items():
        app.post(f"/api/{name}", responses={**STATE, **WRITE}, description=text)(_action(name))

    # --- the control lock -------------------------------------------------------------------------
    @app.post("/api/control/acquire", response_model=LeaseOut, responses=WRITE)
    def acquire(body: AcquireBody | None = None, authorization: Auth = None) -> LeaseOut:
        b = body or AcquireBody()
        lease = rt().hub.acquire(bearer_token(authorization), b.owner, b.force)
        return LeaseOut(lease=lease, owner=b.owner)

    @app.post("/api/control/release", response_model=Ok, responses=WRITE)
    def release(authorization: Auth = None, x_control_lease: Lease = None) -> Ok:
        hub = rt().hub
        hub.check_token(bearer_token(authorization))
        if x_control_lease is None:
            hub.lock.check(None)
        hub.release(bearer_token(authorization), x_control_lease or "")
        return Ok()

    @app.post("/api/control/renew", response_model=Ok, responses=WRITE, description="Refresh the lease timer.")
    def renew(authorization: Auth = None, x_control_lease: Lease = None) -> Ok:
        rt().hub.renew(bearer_token(authorization), x_control_lease)
        return Ok()

    # --- the simulated world ----------------------------------------------------------------------
    SIM = {200: {"model": Ok}, **WRITE, **_err(404)}

    def world(authorization: str | None, lease: str | None, make: Callable[[], Command]) -> Ok:
        hub = rt().hub
        if not hub.simulated:
            raise NotAvailable(f"no simulated world on the {hub.backend!r} backend")
        hub.check_token(bearer_token(authorization))
        hub.lock.check(lease, refresh=False)
        try:
            command = make()
        except ValueError as exc:
            raise _field_error(exc) from None
        hub.apply(bearer_token(authorization), lease, command)
        return Ok()

    @app.put("/api/sim/payload", response_model=Ok, responses=SIM)
    def sim_payload(body: PayloadBody, authorization: Auth = None, x_control_lease: Lease = None) -> Ok:
        return world(authorization, x_control_lease, body.to_world)

    @app.put("/api/sim/external_force", response_model=Ok, responses=SIM)
    def sim_force(body: ExternalForceBody, authorization: Auth = None, x_control_lease: Lease = None) -> Ok:
        def make() -> Command:
            snap = rt().hub.latest()
            return body.to_world(snap.t_s if snap else 0.0)

        return world(authorization, x_control_lease, make)

    @app.put("/api/sim/wall", response_model=Ok, responses=SIM)
    def sim_wall(body: WallBody, authorization: Auth = None, x_control_lease: Lease = None) -> Ok:
        return world(authorization, x_control_lease, body.to_world)

    # --- recordings -------------------------------------------------------------------------------
    def rec_out(rec_id: str) -> RecordingOut:
        info = rt().recordings.get(rec_id)
        if info is None:
            raise NotAvailable(f"no recording {rec_id!r}")
        return RecordingOut(**info.__dict__)

    def writer_ok(authorization: str | None, lease: str | None) -> None:
        hub = rt().hub
        hub.check_token(bearer_token(authorization))
        hub.lock.check(lease)

    @app.post("/api/recordings", response_model=RecordingOut, responses=WRITE)
    def start_recording(
        body: RecordingBody | None = None, authorization: Auth = None, x_control_lease: Lease = None
    ) -> RecordingOut:
        writer_ok(authorization, x_control_lease)
        try:
            rec = rt().recordings.start(body.name if body else None)
        except ValueError as exc:
            raise _field_error(exc) from None
        return rec_out(rec.id)

    @app.post("/api/recordings/{rec_id}/stop", response_model=RecordingOut, responses={**WRITE, **_err(404)})
    def stop_recording(rec_id: RecId, authorization: Auth = None, x_control_lease: Lease = None) -> RecordingOut:
        writer_ok(authorization, x_control_lease)
        if rt().recordings.stop(rec_id) is None:
            raise NotAvailable(f"no recording {rec_id!r}")
        return rec_out(rec_id)

    @app.get("/api/recordings", response_model=list[RecordingOut], responses=READ)
    def list_recordings(authorization: Auth = None) -> list[RecordingOut]:
        rt().hub.check_read(bearer_token(authorization))
        return [RecordingOut(**i.__dict__) for i in rt().recordings.list()]

    FILE = {200: {"content": {"application/octet-stream": {}}}, **READ, **_err(404)}

    @app.get("/api/recordings/{rec_id}.mcap", response_class=FileResponse, responses=FILE)
    def get_mcap(rec_id: RecId, authorization: Auth = None) -> FileResponse:
        rt().hub.check_read(bearer_token(authorization))
        path = rt().recordings.mcap_path(rec_id)
        if path is None:
            raise NotAvailable(f"no recording {rec_id!r}")
        return FileResponse(path, media_type="application/octet-stream", filename=path.name)

    @app.get("/api/recordings/{rec_id}.csv", response_class=FileResponse, responses={**FILE, **_err(409)})
    def get_csv(rec_id: RecId, authorization: Auth = None) -> FileResponse:
        rt().hub.check_read(bearer_token(authorization))
        recs = rt().recordings
        rec = recs.get(rec_id)
        if rec is not None and rec.running:
            raise LockConflict(f"recording {rec_id!r} is still running: stop it first")
        path = recs.csv_path(rec_id)
        if path is None:
            raise NotAvailable(f"no recording {rec_id!r}")
        return FileResponse(path, media_type="text/csv", filename=path.name)

    from server.ws import add_websocket

    add_websocket(app, rt)
    return app
