"""``/api/ws``: telemetry at ``?rate_hz=`` (1-100), and commands.

Server -> client: one JSON text message per sample, the fields of ``GET /api/state`` plus ``seq``
(1, 2, ...) and ``stamp_s`` (server wall clock when sent, ``time.time()``). Samples are the latest
snapshot at send time (latest value wins: nothing queues in the server).

Plain clients (the default): the server sends at the asked rate for as long as the client reads, no
acknowledgements needed (``async for msg in ws`` is enough). A client that reads slower than that, or
stops reading, skips samples: while its socket does not take the next one, its slots are skipped (never
queued, never sent in a burst later), and neither the loop nor any other client waits for it. Served with
``BoundedWebSocketProtocol`` (``uvicorn.Config(ws=...)``), a socket holds at most ``SEND_BUFFER_BYTES`` on
the server side, so a stalled client reads about a second of old samples on resuming, then fresh ones
(without it the kernel's send-buffer autotuning lets megabytes, tens of seconds, pile up).

Credit window (``?ack=1``): the client acknowledges with ``{"ack": <seq>}``; the server sends only while
``seq - acked < window`` (``?window=``, default 8) and skips samples otherwise, so a client that stops
reading holds at most ``window`` stale samples in the socket buffers and gets fresh data right after them
when it reads again.

Commands (same bodies as REST): ``{"id": any, "cmd": "mode"|"gains"|"enable"|"disable"|"stop"|"reset"|
"acquire"|"release"|"renew"|"payload"|"external_force"|"wall", "token": str, "lease": str, "body": {...}}``
-> ``{"type": "reply", "id": ..., "status": 200|401|403|404|409|422|429, "detail": str, ...}``. The loop's
refusals are 409 with its reason, and ``stop`` needs the token but not the lease, as in REST. Every command is a
write: the viewer token gets 403, an address with too many wrong tokens 429 (``server.console.access``).
Read access with ``read_requires_token`` (default off loopback): the viewer's or the operator's token in
``Authorization: Bearer``, never in the URL (a URL ends up in proxies' logs): ``?token=`` is refused (1008).
A missing/wrong token or a bad ``rate_hz``/``window`` closes the socket with code 1008 and the reason. A malformed
frame (binary, not JSON, not an object, a field of the wrong type) gets a 422 reply naming what is wrong, and the
socket stays open (``server.console.ws_frames``). At most ``max_viewers`` sockets at once: one more is refused with
HTTP 503 (``server.console.limits.ViewerLimit``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import time
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect, status
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from controller.commands import ArmCommand, Command
from controller.types import ControlRequest
from server.console.access import Access
from server.console.auth import bearer_token
from server.console.limits import AdmittedHandshakes
from server.console.schemas import AcquireBody, ExternalForceBody, GainsBody, ModeBody, PayloadBody, WallBody
from server.console.seams import wait_applied
from server.console.ws_frames import command_problem, error_reply, receive_message
from server.errors import NotAvailable, PortError

if TYPE_CHECKING:
    from server.console.hub import Hub

ACTIONS = ("enable", "disable", "stop", "reset")
TOKEN_IN_URL = "a token in the URL is refused (URLs end up in logs): send Authorization: Bearer <token>"


def _command(hub: Hub, cmd: str, body: dict[str, Any]) -> Command:
    """The frozen command for a WS ``cmd`` + body (pydantic ValidationError / ValueError when invalid)."""
    if cmd in ACTIONS:
        return ArmCommand(cmd)  # type: ignore[arg-type]
    if cmd == "mode":
        return ControlRequest(mode=ModeBody.model_validate(body).to_command())
    if cmd == "gains":
        return ControlRequest(gains_change=GainsBody.model_validate(body).to_change())
    if not hub.simulated and cmd in ("payload", "external_force", "wall"):
        raise NotAvailable(f"no simulated world on the {hub.backend!r} backend")
    if cmd == "payload":
        return PayloadBody.model_validate(body).to_world()
    if cmd == "external_force":
        snap = hub.latest()
        return ExternalForceBody.model_validate(body).to_world(snap.t_s if snap else 0.0)
    if cmd == "wall":
        return WallBody.model_validate(body).to_world()
    raise ValueError(f"cmd must be one of {(*ACTIONS, 'mode', 'gains', 'payload', 'external_force', 'wall')}")


def handle_command(hub: Hub, access: Access, address: str, msg: dict[str, Any]) -> dict[str, Any]:
    """Run one WS command of the client at ``address`` (blocking: call from a worker thread); the reply to send.
    Every command is a write (``server.console.access``: the viewer token 403, too many wrong tokens 429)."""
    reply: dict[str, Any] = {"type": "reply", "id": msg.get("id"), "status": 200}
    if (problem := command_problem(msg)) is not None:
        return error_reply(problem, msg.get("id"))
    cmd, token, lease = msg.get("cmd"), msg.get("token"), msg.get("lease")
    body = msg.get("body") or {}
    try:
        if not isinstance(body, dict) or not isinstance(cmd, str):
            raise ValueError("cmd must be a string and body an object")
        if cmd == "acquire":
            b = AcquireBody.model_validate(body)
            reply["lease"] = access.write(token, address, "ws acquire", lambda: hub.acquire(token, b.owner, b.force))
        elif cmd == "release":
            access.write(token, address, "ws release", lambda: hub.release(token, lease or ""))
        elif cmd == "renew":
            access.write(token, address, "ws renew", lambda: hub.renew(token, lease))
        else:
            kind = f"ws {cmd}"
            owner = access.write(
                token, address, kind, lambda: hub.authorize(token, lease, needs_lease=cmd != "stop", kind=kind)
            )
            wait_applied(hub.dispatch(_command(hub, cmd, body), owner))
    except PortError as exc:
        reply.update(status=exc.status, detail=str(exc.args[0]) if exc.args else "")
    except ValidationError as exc:
        first = exc.errors()[0]
        reply.update(status=422, detail=f"{'.'.join(str(p) for p in first['loc'])}: {first['msg']}")
    except ValueError as exc:
        reply.update(status=422, detail=str(exc))
    except Exception as exc:  # never a dropped socket: the client is told what failed
        reply.update(status=500, detail=f"the command failed: {type(exc).__name__}: {exc}")
    return reply


#: What one WebSocket may hold unsent on the server [bytes]: the kernel's send buffer, and as much again
#: in asyncio's (above it, a send waits and the sender skips slots). ~60 samples of ~1.1 kB.
SEND_BUFFER_BYTES = 32 * 1024


class BoundedWebSocketProtocol(AdmittedHandshakes):
    """uvicorn's WebSocket protocol with bounded send buffers, so a stalled reader holds little stale data."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        if isinstance(transport, asyncio.WriteTransport):
            transport.set_write_buffer_limits(high=SEND_BUFFER_BYTES)


#: Rates a client may ask for [Hz], inclusive.
RATE_BOUNDS_HZ = (1.0, 100.0)
#: Credit windows (``?ack=1``) a client may ask for [samples], inclusive.
WINDOW_BOUNDS = (1, 10_000)


class _Client:
    """One connected socket. window: the credit window (None: a plain latest-value stream);
    seq: samples sent; skipped: send slots skipped (the client was not taking them)."""

    def __init__(self, ws: WebSocket, hub: Hub, access: Access, rate_hz: float, window: int | None) -> None:
        self.ws, self.hub, self.access, self.rate_hz, self.window = ws, hub, access, rate_hz, window
        self.address = ws.client.host if ws.client is not None else "unknown"
        self.seq = 0
        self.acked = 0
        self.skipped = 0
        self.send_lock = asyncio.Lock()

    async def send(self, text: str) -> None:
        async with self.send_lock:
            await self.ws.send_text(text)

    async def sender(self) -> None:
        aio = asyncio.get_running_loop()
        period = 1.0 / self.rate_hz
        next_t = aio.time()
        while True:
            next_t += period
            delay = next_t - aio.time()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -period:  # the last send waited for a slow reader: skip the slots it missed
                missed = int(-delay / period)
                self.skipped += missed
                next_t += missed * period
            if self.window is not None and self.seq - self.acked >= self.window:
                self.skipped += 1
                continue
            state = self.ws.app.state.shared_state.text()  # one per 5 ms for all viewers (shared_state)
            if state is None:
                continue
            self.seq += 1
            text = f'{{"seq":{self.seq},"stamp_s":{time.time():.6f},{state[1:]}'
            await self.send(text)

    async def receiver(self) -> None:
        while True:
            msg, error = await receive_message(self.ws)  # a malformed frame: a reply naming it, the socket stays
            if msg is None:
                await self.send(json.dumps(error))
                continue
            ack = msg.get("ack")
            if isinstance(ack, int) and not isinstance(ack, bool):
                self.acked = max(self.acked, min(ack, self.seq))
            if "cmd" in msg:
                reply = await run_in_threadpool(handle_command, self.hub, self.access, self.address, msg)
                await self.send(json.dumps(reply))


router = APIRouter()


@router.websocket("/api/ws")
async def telemetry(
    websocket: WebSocket,
    rate_hz: Annotated[float, Query()] = 20.0,
    ack: Annotated[bool, Query(description="1: credit-window flow control with {'ack': seq}")] = False,
    window: Annotated[int, Query(description="the credit window with ack=1 [samples]")] = 8,
) -> None:
    hub: Hub = websocket.app.state.runtime.hub
    access: Access = websocket.app.state.access
    address = websocket.client.host if websocket.client is not None else "unknown"
    await websocket.accept()
    try:
        if "token" in websocket.query_params:
            raise ValueError(TOKEN_IN_URL)
        access.read(bearer_token(websocket.headers.get("authorization")), address, "ws stream")
        lo, hi = RATE_BOUNDS_HZ
        if not lo <= rate_hz <= hi:
            raise ValueError(f"rate_hz must be within [{lo:g}, {hi:g}], got {rate_hz!r}")
        if ack and not WINDOW_BOUNDS[0] <= window <= WINDOW_BOUNDS[1]:
            raise ValueError(f"window must be within [{WINDOW_BOUNDS[0]}, {WINDOW_BOUNDS[1]}], got {window!r}")
    except (PortError, ValueError) as exc:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=str(exc)[:120])
        return
    client = _Client(websocket, hub, access, rate_hz, window if ack else None)
    tasks = [asyncio.create_task(client.sender()), asyncio.create_task(client.receiver())]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for t in done:
            err = t.exception()
            if err is not None and not isinstance(err, WebSocketDisconnect | RuntimeError | OSError):
                raise err
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t
