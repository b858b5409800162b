"""Replacing the virtual fixtures, the one sequence for ``PUT /api/fixtures`` and the operator page.

The file is staged first (a temporary file beside it, fsynced: the step a full disk fails, before the loop is
told), then the loop applies the fixtures, then the rename commits the file (``server.formats.fixtures``), then
the hub serves them; so the API, the loop and the file agree whether the disk is full or the loop refuses.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future
from pathlib import Path
from typing import Protocol

from controller.commands import Command
from server.console.seams import wait_applied
from server.errors import storage_error
from server.formats import fixtures as fixtures_store
from server.formats.fixtures import NamedFixtures


class FixturesHolder(Protocol):
    """What the sequence needs of the hub (``server.console.hub.Hub``)."""

    fixtures_lock: threading.Lock
    settings_dir: Path | None
    named_fixtures: NamedFixtures

    def dispatch(self, command: Command, owner: str) -> Future[None]: ...


def put_fixtures(hub: FixturesHolder, owner: str, named: NamedFixtures) -> None:
    """Replace the fixtures for ``owner`` (token and lease already checked), under ``hub.fixtures_lock``.

    ``InsufficientStorage`` (507) when the disk refuses the staged file: nothing applied. The loop's refusal
    (``Refused``, 409): the staged file removed. A failed rename: the loop gets the previous fixtures back, 507.
    """
    with hub.fixtures_lock:
        try:
            staged = fixtures_store.staged(hub.settings_dir, named)
        except OSError as exc:
            raise storage_error("the fixtures", exc) from None
        try:
            wait_applied(hub.dispatch(named.config, owner))
        except BaseException:
            if staged is not None:
                staged.discard()
            raise
        try:
            if staged is not None:
                staged.commit()
        except OSError as exc:
            wait_applied(hub.dispatch(hub.named_fixtures.config, owner))
            raise storage_error("the fixtures", exc) from None
        hub.named_fixtures = named
