"""Zenoh live: the console's state and events for other processes and machines (``eclipse-zenoh``), read-only.

``ZenohLive(hub, arm, listen=..., connect=..., rate_hz=50)`` opens one Zenoh session in the console process
(or the in-process runtime of headless runs; never the control process), and publishes:

- ``wpconsole/<arm>/state``: the fields of ``GET /api/state`` as JSON (the hub's cached encoding), once per
  period from one feeder thread (``server.console.live.feed.Feeder``): one ``put`` whatever the number of
  subscribers (Zenoh does the fan-out, congestion control DROP: a slow subscriber never blocks the feed);
- ``wpconsole/<arm>/events``: the hub's events and every change of the fault set (JSON);
- ``wpconsole/<arm>/config``: a queryable answering with ``GET /api/config``'s JSON;
- a liveliness token ``wpconsole/<arm>/alive`` while the console serves.

Commands stay on REST and the WebSocket (token and lease): nothing here subscribes to anything.
With an explicit ``listen`` or ``connect`` endpoint multicast scouting is off (only the named peers). ``tls``
(``ZenohTls``): the certificate a ``tls/`` listen endpoint presents and the CA a ``tls/`` connect trusts.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from controller.types import Snapshot
from server.console.hub import Hub
from server.console.live.feed import Feeder, fault_event

log = logging.getLogger("wpconsole.zenoh")


class ZenohUnavailable(RuntimeError):
    """The Zenoh session could not open (e.g. the listen endpoint is in use); the message says why."""


def key_prefix(arm: str) -> str:
    return f"wpconsole/{arm}"


def session_config(listen: str | None, connect: str | None, tls: ZenohTls | None = None) -> zenoh.Config:
    """A peer's configuration listening on / connecting to the given endpoints; ``tls``: the certificate and key
    its ``tls/`` listen endpoint presents and the CA it trusts on a ``tls/`` connect endpoint."""
    cfg = zenoh.Config()
    if tls is not None:
        for key, path in (("listen_certificate", tls.cert), ("listen_private_key", tls.key)):
            cfg.insert_json5(f"transport/link/tls/{key}", json.dumps(str(path)))
        root = tls.ca if tls.client_ca is None else tls.client_ca
        if root is not None:
            cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(root)))
        if tls.client_ca is not None:
            cfg.insert_json5("transport/link/tls/enable_mtls", "true")
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect is not None:
        cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    if listen is not None or connect is not None:
        cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


@dataclass(frozen=True)
class ZenohTls:
    """PEM files for ``tls/`` endpoints: the certificate and key presented, and the CA trusted (None: none).
    ``client_ca``: mutual TLS, a subscriber must present a certificate of this CA (Zenoh's one root CA then)."""

    cert: Path
    key: Path
    ca: Path | None = None
    client_ca: Path | None = None


class ZenohLive:
    """The Zenoh publisher of ``hub`` under ``wpconsole/<arm>/`` at ``rate_hz``."""

    def __init__(
        self,
        hub: Hub,
        arm: str,
        *,
        listen: str | None = None,
        connect: str | None = None,
        rate_hz: float = 50.0,
        config_json: str = "{}",
        tls: ZenohTls | None = None,
    ) -> None:
        self.hub = hub
        self.prefix = key_prefix(arm)
        self.listen, self.connect = listen, connect
        self.tls = tls
        self._config_json = config_json
        self._faults: tuple[str, ...] | None = None
        self._events_lock = threading.Lock()
        self.feeder = Feeder("zenoh-feed", hub.latest, rate_hz, self._publish)
        self._session: Any = None
        self._state: Any = None
        self._events: Any = None
        self._queryable: Any = None
        self._token: Any = None

    @property
    def published(self) -> int:
        """State publications so far (one per period with a new snapshot, whatever the subscribers)."""
        return self.feeder.published

    def start(self) -> None:
        """Open the session, declare everything, start the feed; ``ZenohUnavailable`` with the reason."""
        try:
            self._session = zenoh.open(session_config(self.listen, self.connect, self.tls))
        except zenoh.ZError as exc:
            raise ZenohUnavailable(f"Zenoh session (listen {self.listen}, connect {self.connect}): {exc}") from None
        s = self._session
        drop = zenoh.CongestionControl.DROP
        self._state = s.declare_publisher(f"{self.prefix}/state", congestion_control=drop, express=True)
        self._events = s.declare_publisher(f"{self.prefix}/events", congestion_control=drop)
        self._queryable = s.declare_queryable(f"{self.prefix}/config", self._answer_config)
        self._token = s.liveliness().declare_token(f"{self.prefix}/alive")
        self.feeder.start()

    def stop(self) -> None:
        self.feeder.stop()
        if self._session is not None:
            self._token.undeclare()
            self._session.close()
            self._session = None

    def event(self, message: dict[str, Any]) -> None:
        """An ``/events`` message (any thread), with ``stamp_s`` the wall clock [s since the epoch]."""
        if self._events is None:
            return
        with self._events_lock:
            self._events.put(json.dumps({"stamp_s": time.time(), **message}, default=str))

    def _answer_config(self, query: zenoh.Query) -> None:
        query.reply(f"{self.prefix}/config", self._config_json)

    def _publish(self, snap: Snapshot) -> None:
        self._faults, change = fault_event(self._faults, snap)
        if change is not None:
            self.event(change)
        self._state.put(self.hub.state_json(snap))
