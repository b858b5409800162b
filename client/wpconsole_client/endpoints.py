"""The methods of ``Console`` and ``AsyncConsole``, made from the request builders of ``api.py``.

``sync_method(api.mode)`` is a method with ``api.mode``'s signature and docstring that runs the call and
returns its answer; ``async_method(api.mode)`` the same as a coroutine. Both consoles list the same
builders (``METHODS``), so they have the same methods with the same signatures.
"""

from __future__ import annotations

import functools
from collections.abc import Awaitable, Callable
from typing import Any, Concatenate, ParamSpec, Protocol, TypeVar

from wpconsole_client import api
from wpconsole_client.api import Call

P = ParamSpec("P")
T = TypeVar("T")


class SyncRunner(Protocol):
    def _run(self, call: Call[T]) -> T: ...


class AsyncRunner(Protocol):
    async def _run(self, call: Call[T]) -> T: ...


def sync_method(builder: Callable[P, Call[T]]) -> Callable[Concatenate[Any, P], T]:
    """A method that runs ``builder(...)``'s call and returns its decoded answer."""

    @functools.wraps(builder)
    def method(self: SyncRunner, *args: P.args, **kwargs: P.kwargs) -> T:
        return self._run(builder(*args, **kwargs))

    return method


def async_method(builder: Callable[P, Call[T]]) -> Callable[Concatenate[Any, P], Awaitable[T]]:
    """A coroutine method that runs ``builder(...)``'s call and returns its decoded answer."""

    @functools.wraps(builder)
    async def method(self: AsyncRunner, *args: P.args, **kwargs: P.kwargs) -> T:
        return await self._run(builder(*args, **kwargs))

    return method


#: The REST calls both consoles have as methods of the same name (the lock's calls are ``control()``'s).
METHODS: tuple[Callable[..., Call[Any]], ...] = (
    api.state, api.config, api.health, api.control_status,
    api.mode, api.gains, api.enable, api.disable, api.stop, api.reset,
    api.payload, api.identify_payload, api.rebias, api.fixtures, api.set_fixtures, api.stability,
    api.set_collision,
    api.teach_start, api.teach_stop, api.taught_paths, api.taught_path, api.delete_path, api.replay, api.stop_replay,
    api.start_recording, api.stop_recording, api.recordings,
    api.sim_payload, api.sim_force, api.sim_wall,
)  # fmt: skip
