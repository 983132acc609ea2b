"""The store's own lock: one writer at a time, dropped by the kernel when its process dies."""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from taxons.io.store.layout import LOCK_FILE
from taxons.io.store.schema import StoreError

__all__ = ["StoreLock"]


class StoreLock:
    """An exclusive lock on a store directory, held while a run writes it."""

    def __init__(self, path: Path):
        self.path = path
        self._fd: int | None = None

    def acquire(self) -> None:
        """Takes the lock.

        Raises:
            StoreError: another live process holds it.
        """
        lock = self.path / LOCK_FILE
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise StoreError(
                    f"{self.path}: in use by a running taxons (pid {holder}); "
                    "wait for it or stop it first"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    @staticmethod
    def check_free(path: Path) -> None:
        """Raises :class:`StoreError` when a live process holds the lock of the store at
        ``path``; does nothing where there is no lock file (and creates none)."""
        lock = Path(path) / LOCK_FILE
        try:
            fd = os.open(lock, os.O_RDONLY)
        except OSError:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            raise StoreError(
                f"{path}: in use by a running taxons (pid {holder}); wait for it or stop it first"
            ) from None
        finally:
            os.close(fd)
