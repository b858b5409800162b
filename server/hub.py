"""The hub: the one path from every front end (REST, WebSocket, the viser page) to the control loop.

Implements ``web.port.ConsolePort``: token check (constant time), lease check (409 naming the
holder), command routing (controller requests and arm actions to the loop's inbox; simulated-world
values straight to the simulator, which swaps them atomically), the lease inactivity timeout (the
holder loses the lock and the arm holds: disabled), and an audit trail (``/command`` and ``/events``
in running recordings; forced acquires and expiries also to the log, never the token).
"""

from __future__ import annotations

import json
import logging
import threading
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import asdict
from typing import Any

from controller.kinematics import ArmModel
from controller.modes import DEFAULT_MODE, PRESETS
from controller.types import ControlRequest, Gains, Snapshot
from hardware.backends import SimWorld
from server.auth import ControlLock, TokenCheck
from server.loop import ControlLoop
from server.recorder import Recordings
from server.schemas import state_dict
from web.port import ArmCommand, Command, ControlStatus, LockConflict, NotAvailable, PortError, Refused

STOP = ArmCommand("stop")

log = logging.getLogger("wpconsole.server")

#: How long a REST call waits for the loop to apply a command [s].
APPLY_TIMEOUT_S = 2.0


class Hub:
    """Checks and routes commands. ``world``: the simulated world (None on the real arm)."""

    def __init__(
        self,
        loop: ControlLoop,
        arm_model: ArmModel,
        *,
        token: str,
        world: SimWorld | None = None,
        recordings: Recordings | None = None,
        lease_timeout_s: float = 5.0,
        read_requires_token: bool = False,
    ) -> None:
        self.loop = loop
        self._arm = arm_model
        self._token = TokenCheck(token)
        self.lock = ControlLock(lease_timeout_s)
        self.world = world
        self.recordings = recordings
        self.read_requires_token = read_requires_token
        self._json_cache: tuple[int, ControlStatus, str] | None = None
        self._watch_stop = threading.Event()
        self._watcher: threading.Thread | None = None

    # --- ConsolePort ------------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return self.loop.backend

    @property
    def simulated(self) -> bool:
        return self.world is not None

    @property
    def arm(self) -> ArmModel:
        return self._arm

    def latest(self) -> Snapshot | None:
        return self.loop.latest()

    def control_status(self) -> ControlStatus:
        return self.lock.status()

    def acquire(self, token: str | None, owner: str, force: bool = False) -> str:
        self._token.check(token)
        lease, displaced = self.lock.acquire(owner, force)
        if displaced is not None:
            log.warning("control lock forcibly taken from %r by %r", displaced.owner, owner)
            self._event("lock_forced", owner=owner, previous_owner=displaced.owner)
        else:
            self._event("lock_acquired", owner=owner)
        return lease.id

    def release(self, token: str | None, lease: str) -> None:
        self._token.check(token)
        held = self.lock.release(lease)
        self.loop.submit(ArmCommand("disable"))
        self._event("lock_released", owner=held.owner)

    def send(self, token: str | None, lease: str | None, command: Command) -> None:
        self.submit(token, lease, command)

    # --- beyond the port --------------------------------------------------------------------------
    def check_token(self, token: str | None) -> None:
        self._token.check(token)

    def check_read(self, token: str | None) -> None:
        """Reading is open unless ``read_requires_token``."""
        if self.read_requires_token:
            self._token.check(token)

    def renew(self, token: str | None, lease: str | None) -> None:
        """Refresh the lease's inactivity timer."""
        self._token.check(token)
        self.lock.check(lease)

    def submit(self, token: str | None, lease: str | None, command: Command) -> Future[None] | None:
        """Check token and lease, then route ``command``; the loop's future (None for world commands).

        STOP is the one exception to the lease: anyone with the operator token may stop the arm, whoever
        holds the lock (a person next to the arm must never have to take control first to stop it).
        """
        self._token.check(token)
        if command == STOP:
            stop = self.loop.submit(command)
            self._command(command, self._stopper(lease))
            return stop
        held = self.lock.check(lease)
        fut: Future[None] | None
        if isinstance(command, ControlRequest | ArmCommand):
            fut = self.loop.submit(command)
        elif self.world is None:
            raise NotAvailable(f"simulated-world commands are not available on the {self.backend!r} backend")
        else:
            self.world.set_world(command)
            fut = None
        self._command(command, held.owner)
        return fut

    def _stopper(self, lease: str | None) -> str:
        """Who sent a STOP, for the record: the lock holder's name, or that the sender held no lease."""
        try:
            return self.lock.check(lease, refresh=False).owner
        except LockConflict:
            return "token holder without the control lease"

    def apply(self, token: str | None, lease: str | None, command: Command, timeout_s: float = APPLY_TIMEOUT_S) -> None:
        """``submit`` and wait until the loop applied it; ``Refused`` with the loop's reason otherwise."""
        fut = self.submit(token, lease, command)
        if fut is None:
            return
        try:
            fut.result(timeout=timeout_s)
        except FutureTimeout:
            raise Refused("the control loop did not apply the command in time") from None
        except PortError:
            raise
        except Exception as exc:  # an arm refusal the loop did not wrap
            raise Refused(str(exc)) from exc

    def current_gains(self) -> Gains:
        snap = self.loop.latest()
        if snap is not None:
            return snap.step.gains
        return PRESETS[DEFAULT_MODE.mode]

    def state_json(self, snap: Snapshot) -> str:
        """``state_dict`` as JSON, serialised once per tick however many clients ask."""
        control = self.lock.status()
        cache = self._json_cache
        if cache is not None and cache[0] == snap.tick and cache[1] == control:
            return cache[2]
        text = json.dumps(state_dict(snap, control), allow_nan=False)
        self._json_cache = (snap.tick, control, text)
        return text

    # --- lease watcher ----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the lease-timeout watcher."""
        self._watch_stop.clear()
        self._watcher = threading.Thread(target=self._watch, name="lease-watcher", daemon=True)
        self._watcher.start()

    def stop(self) -> None:
        self._watch_stop.set()
        if self._watcher is not None:
            self._watcher.join(2.0)
            self._watcher = None

    def _watch(self) -> None:
        period = min(0.1, self.lock.timeout_s / 10)
        while not self._watch_stop.wait(period):
            expired = self.lock.expire()
            if expired is not None:
                self.loop.submit(ArmCommand("disable"))
                log.warning(
                    "control lease of %r expired after %.1f s without activity", expired.owner, self.lock.timeout_s
                )
                self._event("lock_expired", owner=expired.owner)

    # --- audit ------------------------------------------------------------------------------------
    def _event(self, event: str, **fields: Any) -> None:
        if self.recordings is not None:
            self.recordings.log("/events", {"event": event, **fields})

    def _command(self, command: Command, owner: str) -> None:
        if self.recordings is None:
            return
        self.recordings.log("/command", {"kind": type(command).__name__, "owner": owner, **_jsonable(command)})


def _jsonable(command: Command) -> dict[str, Any]:
    d = asdict(command)
    return json.loads(json.dumps(d, default=str))
