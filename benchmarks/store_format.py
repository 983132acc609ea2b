"""What the store's format 2 (HDF5 1.10's file format, issue 61) costs against format 1
(``libver="latest"``): a generation's store write, resume's open (``Store.reopen``) and a
reader's ``Store.open``, both formats in the same process.

    .venv/bin/python -m benchmarks.store_format [--generations 300] [--rounds 40] [--dir DIR]

The generations are the maze job's (:func:`benchmarks.store_checksums.maze_records`). The two
formats' writes run alternately, twice each; their opens alternate call by call, so that a
loaded machine slows both alike. Medians are given.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import h5py

from benchmarks.store_checksums import ROOT, maze_records
from taxons.core.job import load_job
from taxons.envs.maze import HardMaze
from taxons.io.store import Store
from taxons.io.store import writer as store_writer
from taxons.run.session import store_schema


def write_run(path: Path, generations: int, version: int) -> tuple[list[float], dict]:
    """Seconds of each generation's store write, and what resume's open needs."""
    job = load_job(ROOT / "jobs" / "maze.toml")
    spec = HardMaze().spec
    real = store_writer.FORMAT_VERSION
    store_writer.FORMAT_VERSION = version
    seconds = []
    try:
        with Store.create(path, schema=store_schema(job, spec), force=True) as store:
            for record in maze_records(job, spec, generations):
                start = time.perf_counter()
                store.append(record)
                seconds.append(time.perf_counter() - start)
            resume = {
                "generation": generations,
                "archive_size": store.archive_size,
                "latents": store.file["archive/latents"][()],
                "job_toml": store.job_text,
            }
    finally:
        store_writer.FORMAT_VERSION = real
    with h5py.File(path / "archive.h5", "r") as f:
        assert f.attrs["format_version"] == version
    return seconds, resume


def timed(call) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: /tmp)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(dir=args.dir))
    writes: dict[int, list[float]] = {1: [], 2: []}
    reopens: dict[int, list[float]] = {1: [], 2: []}
    opens: dict[int, list[float]] = {1: [], 2: []}
    try:
        resume = {}
        for _ in range(2):
            for version in (1, 2):
                seconds, resume[version] = write_run(
                    root / f"f{version}", args.generations, version
                )
                writes[version] += seconds
        for _ in range(args.rounds):
            for version in (1, 2):
                path = root / f"f{version}"
                reopens[version].append(
                    timed(lambda p=path, v=version: Store.reopen(p, **resume[v]).close())
                )
                opens[version].append(timed(lambda p=path: Store.open(p).close()))
    finally:
        shutil.rmtree(root)
    print(f"{args.generations} maze generations into a store on {args.dir or '/tmp'} (medians):")
    for what, got in (
        ("store write per generation", writes),
        ("resume's open (Store.reopen)", reopens),
        ("a reader's Store.open", opens),
    ):
        one, two = statistics.median(got[1]), statistics.median(got[2])
        print(
            f"{what}: {one * 1e3:.3f} ms in format 1, {two * 1e3:.3f} ms in format 2 "
            f"({two / one:.3f}x)"
        )


if __name__ == "__main__":
    main()
