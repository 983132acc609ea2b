"""What issue 59's checks cost: the free-space check before each generation, the reservation
of a generation's bytes in ``archive.h5`` (``posix_fallocate``), and the SHA-256 of the root
attributes checked at every open, each against a baseline run in the same process.

    .venv/bin/python -m benchmarks.space_checks [--generations 300] [--dir DIR]

The generations are the maze job's (:func:`benchmarks.store_checksums.maze_records`); the
checkpoint directory holds a 24 MB autoencoder file, as a maze run's does after its first
training. Each setting runs twice, alternating, and the faster is kept.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from benchmarks.store_checksums import ROOT, maze_records
from taxons.core.job import load_job
from taxons.envs.maze import HardMaze
from taxons.io.checkpoint import CHECKPOINT_DIR, checkpoint_bytes
from taxons.io.space import require_free
from taxons.io.store import Store
from taxons.io.store import reader as store_reader
from taxons.io.store import writer as store_writer
from taxons.run.session import store_schema


def one_run(path: Path, generations: int, reserving: bool) -> tuple[float, float]:
    """Seconds per generation of the store's write, and of the check before a generation."""
    job = load_job(ROOT / "jobs" / "maze.toml")
    spec = HardMaze().spec
    real = store_writer.reserve
    if not reserving:
        store_writer.reserve = lambda *args, **kwargs: None
    write = check = 0.0
    try:
        with Store.create(path, schema=store_schema(job, spec), force=True) as store:
            (path / CHECKPOINT_DIR).mkdir(exist_ok=True)
            (path / CHECKPOINT_DIR / "autoencoder-1.pt").write_bytes(bytes(24_000_000))
            for record in maze_records(job, spec, generations):
                start = time.perf_counter()
                require_free(
                    path, store.write_bound() + checkpoint_bytes(path / CHECKPOINT_DIR), "x"
                )
                check += time.perf_counter() - start
                start = time.perf_counter()
                store.append(record)
                write += time.perf_counter() - start
    finally:
        store_writer.reserve = real
    return write / generations, check / generations


def opening(path: Path, sealed: bool, times: int = 200) -> float:
    """Seconds a ``Store.open`` takes, with the attributes' check or without."""
    real = store_reader.damaged_attributes
    if not sealed:
        store_reader.damaged_attributes = lambda file: []
    try:
        start = time.perf_counter()
        for _ in range(times):
            Store.open(path).close()
        return (time.perf_counter() - start) / times
    finally:
        store_reader.damaged_attributes = real


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: /tmp)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(dir=args.dir))
    try:
        best: dict = {}
        for _ in range(2):
            for reserving in (False, True):
                got = one_run(root / f"r{int(reserving)}", args.generations, reserving)
                old = best.get(reserving, (float("inf"), float("inf")))
                best[reserving] = tuple(min(a, b) for a, b in zip(old, got, strict=True))
            for sealed in (False, True):
                got = opening(root / "r1", sealed)
                best[("open", sealed)] = min(best.get(("open", sealed), float("inf")), got)
    finally:
        shutil.rmtree(root)
    (w0, _), (w1, check) = best[False], best[True]
    o0, o1 = best[("open", False)], best[("open", True)]
    print(f"{args.generations} maze generations into a store on {args.dir or '/tmp'}:")
    print(
        f"store write per generation: {w0 * 1e3:.3f} ms without the reservation, "
        f"{w1 * 1e3:.3f} ms with ({w1 / w0:.3f}x)"
    )
    print(
        f"free-space check before a generation: {check * 1e6:.1f} us "
        f"({check / w1:.4f} of the generation's store write)"
    )
    print(
        f"Store.open: {o0 * 1e3:.3f} ms without the attributes' SHA-256, {o1 * 1e3:.3f} ms "
        f"with ({o1 / o0:.3f}x)"
    )


if __name__ == "__main__":
    main()
