"""Foxglove live: the console's state, frames and force over the Foxglove WebSocket protocol (``foxglove-sdk``).

``FoxgloveLive(hub, host, port, rate_hz, tls)`` runs the SDK's WebSocket server (its I/O on the SDK's own Rust
runtime; ``wss://`` only when ``tls`` gives a certificate and key) and one feeder thread
(``server.console.live.feed.Feeder``) that takes the newest snapshot at ``rate_hz``, encodes it once and logs it
once on each channel, whatever the number of clients. It lives in the console process (or the in-process runtime
of headless runs), never in the control process: ``log()`` holds the GIL.
Nothing is encoded while no client subscribes (``Channel.has_sinks``).

Channels (schemas in ``server.formats.foxglove`` and ``server.recorder.writer.SCHEMAS``, the recordings' own):
``/state`` (the fields of ``GET /api/state``), ``/tf`` (``foxglove.FrameTransforms``), ``/hand_force``
(``foxglove.Vector3``, N), ``/robot_description`` (the URDF, at once to each new subscriber and again every
``DESCRIPTION_PERIOD_S``), ``/events`` (the hub's events and every change of the fault set).
Read-only: the server advertises no client publishing or services.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from controller.types import Snapshot
from server.console.hub import Hub
from server.console.live.feed import Feeder, fault_event
from server.formats.foxglove import (
    FORCE_TOPIC,
    FRAMES_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    SCHEMAS,
    ArmFrames,
    force_message,
    robot_description_message,
    schema_bytes,
)
from server.formats.recording import SCHEMAS as RECORDING_SCHEMAS

log = logging.getLogger("wpconsole.foxglove")

#: The URDF is sent again this often [s] (the protocol has no latched topics).
DESCRIPTION_PERIOD_S = 1.0


class _Listener(ServerListener):
    """The server's callbacks (the SDK's threads): a new subscriber of ``/robot_description`` gets it at once."""

    def __init__(self, live: FoxgloveLive) -> None:
        self._live = live

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        if channel.topic == ROBOT_DESCRIPTION_TOPIC:
            self._live.resend_urdf()


class FoxgloveUnavailable(RuntimeError):
    """The Foxglove server could not start (e.g. its port is in use); the message says which port and why."""


def _channel(ctx: foxglove.Context, topic: str, name: str, schema: dict[str, Any] | bytes) -> foxglove.Channel:
    data = schema if isinstance(schema, bytes) else json.dumps(schema).encode()
    fschema = foxglove.Schema(name=name, encoding="jsonschema", data=data)
    return foxglove.Channel(topic, schema=fschema, message_encoding="json", context=ctx)


class FoxgloveLive:
    """The Foxglove WebSocket server over ``hub`` on ``host:port`` (0 = ephemeral), fed at ``rate_hz``."""

    def __init__(
        self,
        hub: Hub,
        host: str = "127.0.0.1",
        port: int = 8765,
        rate_hz: float = 50.0,
        tls: tuple[bytes, bytes] | None = None,
    ) -> None:
        self.hub = hub
        self.host = host
        #: PEM certificate chain and PKCS#8 key: the server then accepts ``wss://`` only.
        self.tls = tls
        self.requested_port = port
        self._frames = ArmFrames(hub.arm)  # its own pin.Data: this thread's
        self._ctx = foxglove.Context()
        self._state = _channel(self._ctx, "/state", *RECORDING_SCHEMAS["/state"])
        self._events = _channel(self._ctx, "/events", *RECORDING_SCHEMAS["/events"])
        self._tf = _channel(self._ctx, FRAMES_TOPIC, SCHEMAS[FRAMES_TOPIC][0], schema_bytes(FRAMES_TOPIC))
        self._force = _channel(self._ctx, FORCE_TOPIC, SCHEMAS[FORCE_TOPIC][0], schema_bytes(FORCE_TOPIC))
        name, _ = SCHEMAS[ROBOT_DESCRIPTION_TOPIC]
        self._urdf = _channel(self._ctx, ROBOT_DESCRIPTION_TOPIC, name, schema_bytes(ROBOT_DESCRIPTION_TOPIC))
        self._urdf_bytes = json.dumps(robot_description_message(self._frames.urdf)).encode()
        self._urdf_sent_s = 0.0
        self._faults: tuple[str, ...] | None = None
        self._events_lock = threading.Lock()
        self.feeder = Feeder("foxglove-feed", hub.latest, rate_hz, self._publish)
        self._server: Any = None

    @property
    def port(self) -> int:
        """The bound port (after ``start``)."""
        return int(self._server.port) if self._server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"{'wss' if self.tls else 'ws'}://{self.host}:{self.port}"

    def start(self) -> None:
        """Bind and serve; ``FoxgloveUnavailable`` naming the port when it cannot."""
        try:
            self._server = foxglove.start_server(
                name="wpconsole",
                host=self.host,
                port=self.requested_port,
                context=self._ctx,
                server_listener=_Listener(self),
                tls_cert=self.tls[0] if self.tls else None,
                tls_key=self.tls[1] if self.tls else None,
            )
        except RuntimeError as exc:
            raise FoxgloveUnavailable(f"Foxglove server on {self.host}:{self.requested_port}: {exc}") from None
        self.feeder.start()

    def stop(self) -> None:
        self.feeder.stop()
        if self._server is not None:
            self._server.stop()
            self._server = None

    def resend_urdf(self) -> None:
        """Send the URDF with the next publication (a client subscribed to it), not up to a second later."""
        self._urdf_sent_s = 0.0

    def event(self, message: dict[str, Any]) -> None:
        """An ``/events`` message (any thread), with ``stamp_s`` the wall clock [s since the epoch]."""
        if self._events.has_sinks():
            with self._events_lock:
                self._events.log(json.dumps({"stamp_s": time.time(), **message}, default=str).encode())

    # --- feeder thread -----------------------------------------------------------------------------
    def _publish(self, snap: Snapshot) -> None:
        now_ns = time.time_ns()
        self._faults, change = fault_event(self._faults, snap)
        if change is not None:
            self.event(change)
        if self._state.has_sinks():
            self._state.log(self.hub.state_json(snap).encode(), log_time=now_ns)
        if self._tf.has_sinks() and (tf := self._frames.message(snap.arm.q_rad, now_ns)) is not None:
            self._tf.log(json.dumps(tf).encode(), log_time=now_ns)
        if self._force.has_sinks():
            self._force.log(json.dumps(force_message(snap.step.force_n)).encode(), log_time=now_ns)
        if self._urdf.has_sinks() and time.monotonic() - self._urdf_sent_s >= DESCRIPTION_PERIOD_S:
            self._urdf.log(self._urdf_bytes, log_time=now_ns)
            self._urdf_sent_s = time.monotonic()
