"""Files that persist a setting: written whole or not at all, and on the disk before anyone is told.

``stage(path, data)`` writes ``data`` to a temporary file beside ``path`` and fsyncs it: the one step that needs
space, so a full disk fails here, before anything is applied. ``Staged.commit()`` renames it over ``path`` and
fsyncs the directory (no new space needed); ``Staged.discard()`` removes it. Any failure removes the temporary
file and raises the ``OSError`` (its ``filename`` the directory), so a failed write leaves the old file and no
temporary behind. ``write_atomic`` is both steps at once. (PostgreSQL and SQLite treat a full disk the same way:
an error that leaves the state consistent.)
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

#: The suffix of a staged file (``<name>.tmp<pid>``); listings of a directory skip such files.
TMP_SUFFIX = ".tmp"


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _named(exc: OSError, directory: Path) -> OSError:
    """``exc`` again, naming ``directory`` (callers answer with it: where the disk is full)."""
    return OSError(exc.errno, exc.strerror or str(exc), str(directory))


@dataclass(frozen=True)
class Staged:
    """A temporary file on the disk (fsynced), waiting to replace ``path``."""

    path: Path
    tmp: Path

    def commit(self) -> None:
        """Rename it over ``path`` and fsync the directory; OSError (naming the directory) after removing it."""
        try:
            os.replace(self.tmp, self.path)
            _fsync_dir(self.path.parent)
        except OSError as exc:
            self.discard()
            raise _named(exc, self.path.parent) from exc

    def discard(self) -> None:
        with contextlib.suppress(OSError):
            self.tmp.unlink()


def stage(path: Path, data: bytes) -> Staged:
    """``data`` in a fsynced temporary file beside ``path`` (the directory is created); OSError naming the
    directory, no temporary left, when it cannot be written (a full disk: ENOSPC)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}{TMP_SUFFIX}{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise _named(exc, path.parent) from exc
    return Staged(path, tmp)


def write_atomic(path: Path, data: bytes) -> None:
    """``stage`` then ``commit``: ``path`` holds ``data`` (on the disk) or its old content, never half of either."""
    stage(path, data).commit()
