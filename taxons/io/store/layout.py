"""A store's directory: which entries it holds, how one is recognised, and whether it may be
written."""

from __future__ import annotations

import os
import re
from pathlib import Path

from taxons.io.checkpoint import CHECKPOINT_DIR

__all__ = [
    "ARCHIVE_FILE",
    "LOCK_FILE",
    "STORE_OUTPUTS",
    "is_store",
    "not_of_a_store",
    "stores_under",
    "writable",
]

ARCHIVE_FILE = "archive.h5"

LOCK_FILE = "lock"

#: the directories that commands reading a run write into its store (replay, reach)
STORE_OUTPUTS = ("replays", "reach")


def is_store(path: str | Path) -> bool:
    """Whether ``path`` is a run's store directory (it holds an archive file, whatever state
    that file is in: opening it says whether it is whole)."""
    return (Path(path) / ARCHIVE_FILE).is_file()


def stores_under(root: str | Path) -> list[Path]:
    """``root`` itself where it is a store, else every store under it (a campaign's, say),
    sorted; empty where there is none."""
    root = Path(root)
    if is_store(root):
        return [root]
    return sorted(p.parent for p in root.rglob(ARCHIVE_FILE) if p.is_file())


def writable(path: Path) -> bool:
    """Whether ``path`` may be written: on a writable file system, and with a write bit set
    (root passes ``os.access`` whatever the mode, but a user who made a store read-only
    means it)."""
    if os.statvfs(path).f_flag & os.ST_RDONLY:
        return False
    return os.access(path, os.W_OK) and bool(path.stat().st_mode & 0o222)


def not_of_a_store(path: Path) -> str | None:
    """The first entry of directory ``path`` that a taxons store does not hold (a user's
    file, which a new run must not delete), or None."""
    for entry in sorted(path.iterdir()):
        name = entry.name
        if entry.is_dir() and name == CHECKPOINT_DIR:
            for inner in sorted(entry.iterdir()):
                if not re.fullmatch(r"(state\.npz|autoencoder-\d+\.pt)(\.tmp)?", inner.name):
                    return f"{CHECKPOINT_DIR}/{inner.name}"
        elif entry.is_dir() and name in STORE_OUTPUTS:
            continue
        elif not (
            entry.is_file()
            and (
                name in (ARCHIVE_FILE, ARCHIVE_FILE + ".partial", LOCK_FILE)
                or re.fullmatch(r"run(-\d+)?\.rrd", name)
            )
        ):
            return name
    return None
