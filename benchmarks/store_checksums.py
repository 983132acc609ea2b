"""What the store's Fletcher-32 checksums cost: a generation's store write, and reading a
whole store back (``taxons verify``'s pass over every chunk), with checksums and without, in
the same process on the same disk.

    .venv/bin/python -m benchmarks.store_checksums [--generations 300] [--dir DIR]

The generations are the maze job's (100 policies, 5 archived, the buffer slot of the whole
population, a re-encoding of the archive every 30 generations) with random contents (the store
does not compress, so contents do not change the cost). Each setting runs twice, alternating,
and the faster of the two is kept.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from taxons.core.job import load_job
from taxons.core.records import GenerationHistory, GenerationRecord
from taxons.envs.environment import FRAME_SHAPE
from taxons.envs.maze import HardMaze
from taxons.io.store import Store
from taxons.run.session import store_schema

ROOT = Path(__file__).resolve().parent.parent


def maze_records(job, spec, generations: int, seed: int = 0):
    """The maze job's generation records with random contents (the store does not compress,
    so contents do not change the cost), a re-encoding of the archive every interval."""
    rng = np.random.default_rng(seed)
    m, q = job.search.population, job.search.archive_per_generation
    interval = job.autoencoder.train_interval
    for g in range(generations):
        relabel = None
        if g and g % interval == 0:
            relabel = rng.normal(size=(g * q, 10)).astype(np.float32)
        yield GenerationRecord(
            params=rng.normal(size=(q, spec.param_count)).astype(np.float32),
            frames=rng.integers(0, 256, (q, *FRAME_SHAPE), dtype=np.uint8),
            latents=rng.normal(size=(q, 10)).astype(np.float32),
            positions=rng.uniform(0, 600, (q, 2)).astype(np.float32),
            score=rng.random(q).astype(np.float32),
            metric=0,
            history=GenerationHistory(
                generation=g,
                coverage=0.0,
                archive_size=(g + 1) * q,
                metric=0,
                evaluations=(g + 1) * m,
                ae_loss=float("nan"),
                wall_time=0.0,
                time_evaluate=0.0,
                time_autoencoder=0.0,
                time_novelty=0.0,
                faults=0,
            ),
            relabelled=relabel,
            buffer_frames=rng.integers(0, 256, (m, *FRAME_SHAPE), dtype=np.uint8),
        )


def write_run(path: Path, generations: int, checksums: bool) -> tuple[float, float]:
    """Seconds per generation of store writes, and seconds to read every chunk back."""
    job = load_job(ROOT / "jobs" / "maze.toml")
    spec = HardMaze().spec
    seconds = 0.0
    schema = store_schema(job, spec)
    with Store.create(path, schema=schema, checksums=checksums, force=True) as store:
        for record in maze_records(job, spec, generations):
            start = time.perf_counter()
            store.append(record)
            seconds += time.perf_counter() - start
    start = time.perf_counter()
    with Store.open(path) as store:
        assert store.damaged() == []
    return seconds / generations, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: /tmp)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(dir=args.dir))
    try:
        best = {}
        for _ in range(2):
            for checksums in (False, True):
                got = write_run(root / f"c{int(checksums)}", args.generations, checksums)
                old = best.get(checksums, (float("inf"), float("inf")))
                best[checksums] = tuple(min(a, b) for a, b in zip(old, got, strict=True))
    finally:
        shutil.rmtree(root)
    (w0, r0), (w1, r1) = best[False], best[True]
    print(f"{args.generations} maze generations into a store on {args.dir or '/tmp'}:")
    print(
        f"store write per generation: {w0 * 1e3:.2f} ms without checksums, {w1 * 1e3:.2f} ms "
        f"with ({w1 / w0:.2f}x)"
    )
    print(
        f"reading every chunk back:   {r0 * 1e3:.1f} ms without, {r1 * 1e3:.1f} ms with "
        f"({r1 / r0:.2f}x)"
    )


if __name__ == "__main__":
    main()
