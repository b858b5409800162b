"""The hub: the one path from every front end (REST, WebSocket, the viser page) to the control loop.

Implements ``web.port.ConsolePort``. Token check (constant time), lease check (409 naming the holder),
command routing (every command, simulated-world values included, to the loop through ``ControlLink.submit``),
the lease inactivity timeout (the holder loses the lock and the arm holds: disabled), and an audit trail
(``/command`` and ``/events`` in running recordings, ``server.console.audit``: every command with its owner and outcome,
every lock operation; forced acquires and expiries also to the log, never the token). The hub uses the loop
only through ``server.console.seams.ControlLink`` and the recordings only through
``server.console.seams.RecordingStore``, so either may live in another process.

REST checks token and lease once per request (its dependencies call ``check_token`` / ``check_lease``) and
then ``dispatch``es; the WebSocket and the page call ``submit``, which runs the same checks.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

from controller.commands import ArmCommand, Command, FixturesConfig
from controller.kinematics import ArmModel
from controller.types import ControlStatus, ForceSource, Snapshot
from hardware.world import SimWorld, WorldCommand
from server.console.audit import API, PAGE, Audit
from server.console.auth import ControlLock, TokenCheck
from server.console.fixtures_apply import put_fixtures
from server.console.lease_watch import LeaseWatcher
from server.console.seams import (
    APPLY_TIMEOUT_S,
    LOOP_COMMANDS,
    ControlLink,
    RecordingStore,
    running_recordings,
    wait_applied,
)
from server.errors import LockConflict, NotAvailable, PortError
from server.formats import fixtures as fixtures_store
from server.formats.fixtures import NamedFixtures
from server.formats.state import state_dict
from web.port import RecordingRun

STOP = ArmCommand("stop")
DISABLE = ArmCommand("disable")
T = TypeVar("T")

log = logging.getLogger("wpconsole.server")


class Hub:
    """Checks and routes commands to ``link`` (the control loop); ``recordings`` for the audit trail."""

    def __init__(
        self,
        link: ControlLink,
        arm_model: ArmModel,
        *,
        token: str,
        recordings: RecordingStore | None = None,
        lease_timeout_s: float = 5.0,
        read_requires_token: bool = False,
        force_source: ForceSource = "sensor",
        settings_dir: Path | None = None,
    ) -> None:
        self.link = link
        #: Where the loop's ``force_n`` comes from (``ControllerConfig.force_source``).
        self.force_source = force_source
        self._arm = arm_model
        self._token = TokenCheck(token)
        self.lock = ControlLock(lease_timeout_s)
        self.recordings = recordings
        self.audit = Audit(link, lambda: self.recordings)
        self.read_requires_token = read_requires_token
        self._json_cache: tuple[int, ControlStatus, str] | None = None
        self._watcher = LeaseWatcher(self.lock, self._expired)
        #: The virtual fixtures as named by the operator (``server.formats.fixtures``; the loop has the geometry).
        self.settings_dir = settings_dir
        self.named_fixtures = fixtures_store.load(settings_dir) or NamedFixtures()
        self.fixtures_lock = threading.Lock()
        #: Operator pages that took in nothing for a second, resynchronised (``page_resynced``; ``/api/health``).
        self.pages_resynced, self._pages_lock = 0, threading.Lock()

    # --- ConsolePort ------------------------------------------------------------------------------
    @property
    def backend(self) -> str:
        return self.link.backend

    @property
    def simulated(self) -> bool:
        return self.link.simulated

    @property
    def arm(self) -> ArmModel:
        return self._arm

    @property
    def force_limit_n(self) -> float:
        return self.link.force_limit_n

    @property
    def rate_hz(self) -> float:
        return self.link.rate_hz

    def latest(self) -> Snapshot | None:
        return self.link.latest()

    def wait_tick(self, after: int, timeout_s: float) -> Snapshot | None:
        return self.link.wait_tick(after, timeout_s)

    def world(self) -> SimWorld | None:
        return self.link.world_state()

    def control_status(self) -> ControlStatus:
        return self.lock.status()

    def fixtures(self) -> FixturesConfig:
        return self.named_fixtures.config

    def fixture_names(self) -> tuple[str, ...]:
        return self.named_fixtures.names

    def set_fixtures(
        self, token: str | None, lease: str | None, config: FixturesConfig, names: tuple[str, ...]
    ) -> None:
        owner = self.authorize(token, lease, kind="FixturesConfig", origin=PAGE, command=config)
        put_fixtures(self, owner, NamedFixtures(config, names))

    def recordings_running(self) -> tuple[RecordingRun, ...]:
        return () if self.recordings is None else running_recordings(self.recordings)

    def page_resynced(self, client: str, silent_s: float, closed: bool) -> None:
        with self._pages_lock:
            self.pages_resynced += 1
        how = "closed so that it reconnects" if closed else "no plots sent until it caught up"
        log.warning("operator page %s: nothing taken in for %.1f s, %s", client, silent_s, how)
        self.audit.lock("page_resynced", client, silent_s=round(silent_s, 3), closed=closed)

    def acquire(self, token: str | None, owner: str, force: bool = False) -> str:
        self._checked(self._token.check, token, event="lock_acquire", owner=owner)
        return self.acquire_as(owner, force)

    def acquire_as(self, owner: str, force: bool = False) -> str:
        """``acquire`` after the token was checked."""
        lease, displaced = self._checked(self.lock.acquire, owner, force, event="lock_acquire", owner=owner)
        if displaced is not None:
            log.warning("control lock forcibly taken from %r by %r", displaced.owner, owner)
            self.audit.lock("lock_forced", owner, previous_owner=displaced.owner)
        else:
            self.audit.lock("lock_acquired", owner)
        return lease.id

    def release(self, token: str | None, lease: str) -> None:
        self._checked(self._token.check, token, event="lock_release", owner=API)
        self.release_lease(lease)

    def release_lease(self, lease: str | None) -> None:
        """``release`` after the token was checked (LockConflict for a missing or stale lease)."""
        held = self._checked(self.lock.release, lease, event="lock_release", owner=API)
        self.audit.lock("lock_released", held.owner)
        self._hold(held.owner)

    def _hold(self, owner: str) -> None:
        """The arm holds (disabled) when ``owner`` loses the lock; audited as their command."""
        self.audit.watch(self.link.submit(DISABLE), DISABLE, owner)

    def _checked(self, check: Callable[..., T], *args: Any, event: str, owner: str) -> T:
        """``check(*args)``; a refusal (PortError) is audited as a refused lock operation, then raised."""
        try:
            return check(*args)
        except PortError as exc:
            self.audit.lock(event, owner, reason=str(exc.args[0]) if exc.args else type(exc).__name__)
            raise

    def send(self, token: str | None, lease: str | None, command: Command) -> Future[None]:
        return self.submit(token, lease, command, origin=PAGE)

    def renew(self, token: str | None, lease: str | None) -> None:
        """Refresh the lease's inactivity timer."""
        self._token.check(token)
        self.lock.check(lease)

    def start_recording(self, token: str | None, lease: str | None, name: str) -> str:
        recs = self._recordings()
        self.renew(token, lease)
        return recs.start(name).id

    def stop_recording(self, token: str | None, lease: str | None, rec_id: str) -> Path | None:
        recs = self._recordings()
        self.renew(token, lease)
        if recs.stop(rec_id) is None:
            return None
        return recs.mcap_path(rec_id)

    def _recordings(self) -> RecordingStore:
        if self.recordings is None:
            raise NotAvailable("recordings are not served here: use the REST API")
        return self.recordings

    # --- beyond the port --------------------------------------------------------------------------
    def check_token(self, token: str | None) -> None:
        self._token.check(token)

    def check_lease(self, lease: str | None, refresh: bool = True) -> str:
        """The owner of ``lease`` when it holds the control lock (refreshing its timer); LockConflict otherwise."""
        return self.lock.check(lease, refresh=refresh).owner

    def submit(self, token: str | None, lease: str | None, command: Command, origin: str = API) -> Future[None]:
        """Check token and lease, then ``dispatch`` ``command``; the loop's future. ``origin``: the owner
        audited for a refusal without a valid lease (``server.console.audit.API`` or ``PAGE``).

        STOP is the one exception to the lease: anyone with the operator token may stop the arm, whoever
        holds the lock (a person next to the arm must never have to take control first to stop it).
        """
        kind = type(command).__name__
        owner = self.authorize(token, lease, needs_lease=command != STOP, kind=kind, origin=origin, command=command)
        return self.dispatch(command, owner)

    def authorize(
        self,
        token: str | None,
        lease: str | None,
        *,
        needs_lease: bool = True,
        kind: str = "command",
        origin: str = API,
        command: Command | None = None,
    ) -> str:
        """Check the token, then the lease (refreshing it) unless not ``needs_lease`` (STOP); the owner to record.
        A refusal is audited (``kind`` of ``origin``) and raised."""
        try:
            self._token.check(token)
            return self.check_lease(lease) if needs_lease else self.stopper(lease)
        except PortError as exc:
            self.audit.refused(kind, origin, str(exc.args[0]) if exc.args else type(exc).__name__, command)
            raise

    def dispatch(self, command: Command, owner: str) -> Future[None]:
        """Route an already checked ``command`` of ``owner`` to the loop (audited); the loop's future.
        NotAvailable for simulated-world values without a simulated world."""
        fut = self.link.submit(command) if isinstance(command, LOOP_COMMANDS) else self._world_command(command, owner)
        self.audit.command(command, owner)
        self.audit.watch(fut, command, owner)
        return fut

    def _world_command(self, command: WorldCommand, owner: str) -> Future[None]:
        if not self.simulated:
            reason = f"simulated-world commands are not available on the {self.backend!r} backend"
            self.audit.refused(type(command).__name__, owner, reason, command)
            raise NotAvailable(reason)
        return self.link.submit(command)

    def stopper(self, lease: str | None) -> str:
        """Who sent a STOP, for the record: the lock holder's name, or that the sender held no lease."""
        try:
            return self.check_lease(lease, refresh=False)
        except LockConflict:
            return "token holder without the control lease"

    def apply(self, token: str | None, lease: str | None, command: Command, timeout_s: float = APPLY_TIMEOUT_S) -> None:
        """``submit`` and wait until the loop applied it; ``Refused`` with the loop's reason otherwise."""
        wait_applied(self.submit(token, lease, command), timeout_s)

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
        self._watcher.start()

    def stop(self) -> None:
        self._watcher.stop()

    def _expired(self, owner: str) -> None:
        """The holder's lease ran out: the arm holds (disabled), and the trail says so."""
        self._hold(owner)
        log.warning("control lease of %r expired after %.1f s without activity", owner, self.lock.timeout_s)
        self.audit.lock("lock_expired", owner)
