"""Digests of what a run computed, to show that a change keeps archives bit-identical.

For each store given (or every store under a directory), prints one line: the store's path
relative to the root given, then a SHA-256 of every archive dataset (params, frames, latents,
positions, generation, score, metric) and of every history column but the timings
(``wall_time`` and ``time_*``, which differ from run to run). Two trees of stores made by two
versions of the code compare with ``diff``:

    .venv/bin/python scripts/store_digest.py /tmp/before > before.txt
    .venv/bin/python scripts/store_digest.py /tmp/after > after.txt
    diff before.txt after.txt && echo identical
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from taxons.io.store import ARCHIVE_FIELDS, ARCHIVE_FILE, HISTORY_FIELDS, Store


def digest(path: Path) -> str:
    with Store.open(path) as store:
        archive, history = store.archive(), store.history()
    parts = []
    for name in ARCHIVE_FIELDS:
        parts.append(f"{name}={_sha(archive[name])}")
    for name in HISTORY_FIELDS:
        if name != "wall_time" and not name.startswith("time_"):
            parts.append(f"history/{name}={_sha(history[name])}")
    return " ".join(parts)


def _sha(values: np.ndarray) -> str:
    values = np.ascontiguousarray(values)
    return hashlib.sha256(
        str(values.dtype).encode() + str(values.shape).encode() + values.tobytes()
    ).hexdigest()[:16]


def main(roots: list[str]) -> None:
    for root in map(Path, roots):
        stores = (
            [root]
            if (root / ARCHIVE_FILE).exists()
            else sorted(p.parent for p in root.rglob(ARCHIVE_FILE))
        )
        for store in stores:
            print(store.relative_to(root) if store != root else store.name, digest(store))


if __name__ == "__main__":
    main(sys.argv[1:])
