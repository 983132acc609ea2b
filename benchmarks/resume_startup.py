"""Start-up cost of `taxons resume` on a store: everything before the first generation runs.

    .venv/bin/python -m benchmarks.resume_startup store/maze

Works on a copy of the store (in a temporary directory), so the store itself is not touched.
Prints the seconds spent validating and loading the checkpoint, reopening and cutting back the
store, and rebuilding the search (reading the archive and the training buffer), beside the
median time of one generation of that run, as a ratio.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from taxons.checkpoint import CHECKPOINT_DIR, load_autoencoder, load_checkpoint
from taxons.cli import check_environment
from taxons.search import Search
from taxons.store import Store


def main() -> None:
    source = Path(sys.argv[1])
    with tempfile.TemporaryDirectory() as tmp:
        store_dir = Path(tmp) / "store"
        shutil.copytree(source, store_dir, ignore=shutil.ignore_patterns("lock"))
        t0 = time.perf_counter()
        with Store.open(store_dir) as existing:
            job = existing.job
            history = existing.history()
        checkpoint = load_checkpoint(store_dir / CHECKPOINT_DIR)
        ae_state = load_autoencoder(store_dir / CHECKPOINT_DIR, checkpoint.autoencoder_file)
        env = check_environment(job, str(store_dir))
        t1 = time.perf_counter()
        store = Store.reopen(
            store_dir,
            generation=checkpoint.generation,
            archive_size=checkpoint.archive_size,
            latents=checkpoint.latents,
            job_toml=job.to_toml(),
        )
        t2 = time.perf_counter()
        Search.resume(
            job=job,
            spec=env.spec,
            evaluate=env.evaluate,
            store=store,
            checkpoint=checkpoint,
            autoencoder_state=ae_state,
        )
        t3 = time.perf_counter()
        store.close()
    generation = np.median(np.diff(history["wall_time"]))
    total = t3 - t0
    print(f"store: {checkpoint.generation} generations, archive {checkpoint.archive_size}")
    print(f"validate and load checkpoint   {t1 - t0:7.3f} s")
    print(f"reopen and cut back the store  {t2 - t1:7.3f} s")
    print(f"rebuild the search             {t3 - t2:7.3f} s")
    print(
        f"resume start-up, total         {total:7.3f} s "
        f"= {total / generation:.1f} x the median generation ({generation:.3f} s)"
    )


if __name__ == "__main__":
    main()
