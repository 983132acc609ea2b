"""Disk space: what the next writes of a run need, checked and reserved before they are made.

A run that meets a full disk must keep what it wrote before. The checkpoint files are safe by
construction (each is written under a temporary name and renamed whole, and the temporary is
removed when the write fails); ``archive.h5`` is not: HDF5 writes its metadata where it
pleases, and a write that fails half way (``ENOSPC`` in the middle of a flush) can leave a
file that no HDF5 library opens again. So the store *reserves* the bytes a write may add before
it writes: :func:`reserve` allocates them at the end of the file (``posix_fallocate``), where
HDF5 allocates new space, and a disk that cannot give them fails there, before anything of the
generation was written. What a write may add is bounded from the datasets' chunk sizes
(:meth:`taxons.io.store.Store.write_bound`).
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["DiskFullError", "free_bytes", "human", "require_free", "reserve"]


class DiskFullError(OSError):
    """Too little free space for the next write; nothing of it was written.

    The message names the path, the free space and what the write needs.
    """

    def __init__(self, message: str):
        super().__init__(errno.ENOSPC, message)
        self.message = message

    def __str__(self) -> str:
        return self.message


def human(n: float) -> str:
    """Bytes in the nearest unit (1000-based, as ``df -H`` prints)."""
    for unit in ("B", "kB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # unreachable


def free_bytes(path: str | Path) -> int:
    """Bytes an unprivileged writer may still write on the file system of ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def _full(path: Path, free: int, needed: int, what: str) -> DiskFullError:
    return DiskFullError(
        f"{path}: the disk is full: {human(free)} free on its file system, {what} needs "
        f"at least {human(needed)}"
    )


def require_free(path: str | Path, needed: int, what: str) -> None:
    """Raises :class:`DiskFullError` when the file system of ``path`` has fewer than
    ``needed`` bytes free for ``what`` (a phrase: "the next generation and its checkpoint")."""
    free = free_bytes(path)
    if free < needed:
        raise _full(Path(path), free, needed, what)


def reserve(fd: int, offset: int, length: int, *, path: str | Path, what: str) -> None:
    """Allocates ``length`` bytes of the file ``fd`` from ``offset`` on (growing the file where
    they pass its end), so that writes there cannot fail for want of space.

    A file system without ``fallocate`` (some network file systems) is left to its luck: the
    free-space check before it (:func:`require_free`) is then the only guard.

    Raises:
        DiskFullError: the file system has not got the bytes; the file is as it was.
    """
    try:
        os.posix_fallocate(fd, offset, length)
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise _full(Path(path), free_bytes(Path(path).parent), length, what) from None
        if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
            raise
