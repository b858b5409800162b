"""How a child process of the supervisor lives: its settings handed down in the environment, and its death
with the parent (the control process and the console process alike; ``server.supervisor`` starts them)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal

from pydantic import SecretStr

from server.settings import Settings

#: The environment variable that carries the settings (JSON, the tokens excluded) to a child process.
SETTINGS_ENV = "WPCONSOLE_CHILD_SETTINGS"
#: The viewer token travels beside them, like the operator's (``server.supervisor.TOKEN_ENV``).
VIEWER_TOKEN_ENV = "WPCONSOLE_VIEWER_TOKEN"
#: Settings never written into ``SETTINGS_ENV``.
TOKENS = frozenset({"token", "viewer_token"})
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to send ``sig`` when the parent process dies (Linux; ignored elsewhere)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)


def child_settings() -> Settings:
    """The settings the supervisor handed down (the operator token travels separately, in ``WPCONSOLE_TOKEN``;
    the viewer's in ``VIEWER_TOKEN_ENV``, read back here)."""
    settings = Settings.model_validate_json(os.environ[SETTINGS_ENV])
    viewer = os.environ.get(VIEWER_TOKEN_ENV)
    return settings.model_copy(update={"viewer_token": SecretStr(viewer)}) if viewer else settings


def settings_env(settings: Settings) -> str:
    """``settings`` as the child reads them back (``child_settings``): JSON without the tokens."""
    return settings.model_dump_json(exclude=set(TOKENS))
