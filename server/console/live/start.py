"""The live publishers a console runs beside its app, as its settings ask: Foxglove and Zenoh.

``start_live(hub, settings)`` starts them (Foxglove unless ``foxglove`` is off, Zenoh when ``zenoh`` is on) and
routes the hub's ``/events`` to them too (``EventTee`` around ``hub.recordings``); ``LiveServers.stop()``
stops them. Off loopback Foxglove binds loopback unless ``foxglove_public`` (``server.console.tls_policy``); with
a certificate Foxglove serves ``wss://`` and Zenoh's ``tls/`` endpoints present it. Used by the console process
(``server.console.process``) and the in-process runtime (``server.inprocess``).
A server that cannot start raises ``LiveUnavailable`` naming the port or endpoint and the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from server.console.config import served_config
from server.console.hub import Hub
from server.console.live.feed import EventTee
from server.console.tls_policy import foxglove_host
from server.settings import Settings

if TYPE_CHECKING:  # imported when asked for (foxglove-sdk and zenoh take time to load)
    from server.console.live.foxglove import FoxgloveLive
    from server.console.live.zenoh import ZenohLive, ZenohTls


class LiveUnavailable(RuntimeError):
    """A live server could not start (port or endpoint in use, ...)."""


@dataclass
class LiveServers:
    foxglove: FoxgloveLive | None = None
    zenoh: ZenohLive | None = None
    _sinks: list[Callable[[dict[str, Any]], None]] = field(default_factory=list)

    def stop(self) -> None:
        for server in (self.foxglove, self.zenoh):
            if server is not None:
                server.stop()
        self.foxglove = self.zenoh = None
        self._sinks.clear()


def banner_lines(settings: Settings) -> list[str]:
    """The start-up banner's lines for the live servers ``settings`` ask for."""
    lines = []
    if settings.foxglove:
        scheme = "wss" if settings.tls else "ws"
        lines.append(f"  Foxglove:         {scheme}://{foxglove_host(settings)}:{settings.foxglove_port}")
    if settings.zenoh:
        ends = (("listen", settings.zenoh_listen), ("connect", settings.zenoh_connect))
        where = ", ".join(f"{what} {ep}" for what, ep in ends if ep)
        lines.append(f"  Zenoh:            wpconsole/{settings.arm}/state, {where or 'peer with multicast scouting'}")
    return lines


def _foxglove_tls(settings: Settings) -> tuple[bytes, bytes] | None:
    """The certificate chain and PKCS#8 key Foxglove serves ``wss://`` with (the console's), or None."""
    if settings.tls_cert is None or settings.tls_key is None:
        return None
    from server.console.tls import pem_pair

    return pem_pair(settings.tls_cert, settings.tls_key)


def _zenoh_tls(settings: Settings) -> ZenohTls | None:
    if settings.tls_cert is None or settings.tls_key is None:
        return None
    from server.console.live.zenoh import ZenohTls

    return ZenohTls(settings.tls_cert, settings.tls_key, settings.tls_ca, settings.zenoh_client_ca)


def start_live(hub: Hub, settings: Settings) -> LiveServers:
    """Start what ``settings`` ask for; ``LiveUnavailable`` (nothing left running) when one cannot start."""
    live = LiveServers()
    try:
        if settings.foxglove:
            from server.console.live.foxglove import FoxgloveLive, FoxgloveUnavailable

            live.foxglove = FoxgloveLive(
                hub, foxglove_host(settings), settings.foxglove_port, settings.foxglove_rate_hz, _foxglove_tls(settings)
            )
            try:
                live.foxglove.start()
            except FoxgloveUnavailable as exc:
                live.foxglove = None
                raise LiveUnavailable(str(exc)) from None
            live._sinks.append(live.foxglove.event)
        if settings.zenoh:
            from server.console.live.zenoh import ZenohLive, ZenohUnavailable

            live.zenoh = ZenohLive(
                hub, settings.arm, listen=settings.zenoh_listen, connect=settings.zenoh_connect,
                rate_hz=settings.zenoh_rate_hz, config_json=served_config(hub).model_dump_json(),
                tls=_zenoh_tls(settings),
            )  # fmt: skip
            try:
                live.zenoh.start()
            except ZenohUnavailable as exc:
                live.zenoh = None
                raise LiveUnavailable(str(exc)) from None
            live._sinks.append(live.zenoh.event)
    except LiveUnavailable:
        live.stop()
        raise
    if live._sinks and hub.recordings is not None and not isinstance(hub.recordings, EventTee):
        hub.recordings = EventTee(hub.recordings, live._sinks)
    return live
