"""Test support for the fault tests (issue 24): a small tmpfs the test mounts (root; unmounted in a finally), and a
full disk on it."""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

#: The tmpfs the disk tests mount [bytes]: a few MB, so filling it is quick.
TMPFS_BYTES = 4 * 1024 * 1024


@contextlib.contextmanager
def tmpfs(directory: Path, size_bytes: int = TMPFS_BYTES) -> Iterator[Path]:
    """A tmpfs of ``size_bytes`` mounted on ``directory`` (created); unmounted afterwards. Skips without root."""
    directory.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_bytes}", "tmpfs", str(directory)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (root needed): {r.stderr.decode().strip()}")
    try:
        yield directory
    finally:
        subprocess.run(["umount", "-l", str(directory)], check=False)


def free_bytes(directory: Path) -> int:
    st = os.statvfs(directory)
    return st.f_bavail * st.f_frsize


@contextlib.contextmanager
def full(disk: Path) -> Iterator[Path]:
    """The disk ``disk`` filled to the last byte by a filler file, removed afterwards (space freed)."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        for size in (1 << 20, 1 << 16, 1 << 12, 1 << 9, 1):
            block = b"\xff" * size
            with contextlib.suppress(OSError):
                while True:
                    os.write(fd, block)
        try:
            os.write(fd, b"\xff")
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
        else:
            raise AssertionError("the disk took another byte: not full")
        yield filler
    finally:
        os.close(fd)
        filler.unlink()
