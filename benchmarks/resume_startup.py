"""Start-up cost of `taxons resume` on a store: everything before the first generation runs.

    .venv/bin/python -m benchmarks.resume_startup store/maze

Works on a copy of the store (in a temporary directory), so the store itself is not touched.
Prints the seconds :func:`taxons.run.session.resume_run` takes (checking the lock and every chunk,
validating the job, loading the checkpoint, reopening and cutting back the store, and
rebuilding the search's state from the archive and the training buffer), beside the median
time of one generation of that run, as a ratio.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from taxons.io.store import Store
from taxons.run.session import resume_run


def main() -> None:
    source = Path(sys.argv[1])
    with tempfile.TemporaryDirectory() as tmp:
        store_dir = Path(tmp) / "store"
        shutil.copytree(source, store_dir, ignore=shutil.ignore_patterns("lock"))
        with Store.open(store_dir) as existing:
            history = existing.history()
            generations = existing.generations_done
        t0 = time.perf_counter()
        # a budget past the run's, so that a finished run resumes too
        with resume_run(store_dir, generations=generations + 1) as run:
            t1 = time.perf_counter()
            archive_size = len(run.state.archive)
    generation = np.median(np.diff(history["wall_time"]))
    total = t1 - t0
    print(f"store: {generations} generations, archive {archive_size}")
    print(
        f"resume start-up, total         {total:7.3f} s "
        f"= {total / generation:.1f} x the median generation ({generation:.3f} s)"
    )


if __name__ == "__main__":
    main()
