"""The file a recording writes: every write handed to the kernel at once, with room for its end kept ahead.

A recording must end readable however full the disk gets: its last chunk and its summary (indexes, statistics,
footer) still have to be written when nothing else fits. ``ReservedFile`` keeps ``reserve_bytes`` allocated
beyond what it wrote (``fallocate`` with ``FALLOC_FL_KEEP_SIZE``: the space is the file's, its size is unchanged,
so a killed writer leaves no trailing zeros), growing the allocation ``GROW_BYTES`` at a time. When the disk refuses
to grow it, the write still goes into the space already held and ``full`` says why: the recording then ends
(``server.recorder.writer``) and writes its end into its reserve, which no other writer can take. ``close()``
truncates the file to what it wrote (the unused reserve goes back to the disk) and fsyncs it.

The file holds an exclusive ``flock`` while open: ``server.recorder.repair`` never touches a file a live recorder
(this process or another console's on the same directory) is writing; a killed one's lock dies with it.
A filesystem without ``fallocate`` gets plain writes (``reserving`` False): a full disk there is an error of the
write itself, and the file is left for the repair.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import os
from pathlib import Path

#: ``fallocate``'s mode flag: allocate without changing the file's size (linux/falloc.h).
FALLOC_FL_KEEP_SIZE = 1
#: How much more is allocated when the reserve runs short [bytes].
GROW_BYTES = 256 * 1024
_NOT_SUPPORTED = (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)

_libc = ctypes.CDLL(None, use_errno=True)
_fallocate = getattr(_libc, "fallocate", None)
if _fallocate is not None:
    _fallocate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    _fallocate.restype = ctypes.c_int


class ReservedFile:
    """``path`` created (never an existing file: ``FileExistsError``) with ``reserve_bytes`` allocated ahead.

    OSError naming the directory when the reserve cannot be allocated (the file is removed again)."""

    def __init__(self, path: Path, reserve_bytes: int) -> None:
        self.path = Path(path)
        self.reserve_bytes = reserve_bytes
        #: Why the disk refused to grow the allocation (None while it grows): the recording must end now.
        self.full: OSError | None = None
        self.reserving = _fallocate is not None
        self._pos = 0
        self._allocated = 0
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self._grow(reserve_bytes + GROW_BYTES)
        except OSError:
            os.close(self._fd)
            with contextlib.suppress(OSError):
                self.path.unlink()
            raise

    def _grow(self, nbytes: int) -> None:
        """Allocate ``nbytes`` more beyond the allocation; OSError naming the directory when the disk refuses."""
        if not self.reserving:
            return
        assert _fallocate is not None
        if _fallocate(self._fd, FALLOC_FL_KEEP_SIZE, self._allocated, nbytes) == 0:
            self._allocated += nbytes
            return
        code = ctypes.get_errno()
        if code in _NOT_SUPPORTED:
            self.reserving = False
            return
        raise OSError(code, os.strerror(code), str(self.path.parent))

    def write(self, data: bytes) -> int:
        """Write all of ``data``; the reserve is grown first (a refusal sets ``full``, the data still goes in)."""
        n = len(data)
        short = self._pos + n + self.reserve_bytes - self._allocated
        if short > 0 and self.full is None:
            try:
                self._grow(max(short, GROW_BYTES))
            except OSError as exc:
                self.full = exc
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]
        self._pos += n
        return n

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing buffered here: every ``write`` went to the kernel."""

    def close(self) -> None:
        """Give the unused reserve back (truncate to the data), fsync, close (the lock goes with it)."""
        if self._fd < 0:
            return
        fd, self._fd = self._fd, -1
        try:
            os.ftruncate(fd, self._pos)
            os.fsync(fd)
        finally:
            os.close(fd)
