"""Runs the benchmarks and writes what they print into docs/performance.md.

    .venv/bin/python -m benchmarks                 # all of them (about 20 minutes here)
    .venv/bin/python -m benchmarks novelty overlap # some
    .venv/bin/python -m benchmarks --list

Each benchmark runs in its own process (thread settings, simulators and compiled kernels
start fresh) and its output replaces the block between ``<!-- benchmark: NAME -->`` and
``<!-- /benchmark: NAME -->`` in docs/performance.md, with the command that produced it and
the date. The prose around the blocks is the document's own; nothing in a block is typed by
hand. Benchmarks that read a finished run's store are skipped (and their block left as it
was) when the store is absent.
"""

from __future__ import annotations

import argparse
import datetime
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "performance.md"


KHEPERAX = ".kheperax/bin/python"


@dataclass(frozen=True)
class Benchmark:
    name: str
    args: tuple[str, ...]
    #: a store the benchmark reads; skipped without it
    needs: str | None = None


BENCHMARKS = [
    Benchmark("evaluation", ("benchmarks.evaluation",)),
    Benchmark("maze-numpy", ("benchmarks.maze_numpy",)),
    Benchmark("kuka-split", ("benchmarks.kuka_split",)),
    Benchmark("ant-integrator", ("benchmarks.ant_integrator", "--policies", "200")),
    Benchmark("ant-episode", ("benchmarks.ant_episode", "--policies", "60")),
    Benchmark("autoencoder", ("benchmarks.autoencoder_speed",)),
    Benchmark("overlap", ("benchmarks.overlap",)),
    Benchmark("loop-rate", ("benchmarks.loop_rate", "--generations", "30")),
    # the same, then Kheperax in its own virtual environment (benchmarks/loop_rate.py says how)
    Benchmark(
        "loop-kheperax",
        ("benchmarks.loop_rate", "--generations", "30", "--kheperax-python", KHEPERAX),
        KHEPERAX,
    ),
    Benchmark("novelty", ("benchmarks.novelty_scale",)),
    Benchmark("ray", ("benchmarks.ray_backend",)),
    Benchmark("campaign-backends", ("benchmarks.campaign_backends",)),
    Benchmark("recording", ("benchmarks.recording_overhead", "--generations", "40")),
    Benchmark("store-checksums", ("benchmarks.store_checksums", "--dir", "store")),
    Benchmark("store-format", ("benchmarks.store_format",)),
    Benchmark("space-checks", ("benchmarks.space_checks",)),
    Benchmark("maze-run", ("benchmarks.generation_split", "store/maze"), "store/maze"),
    Benchmark("maze-resume", ("benchmarks.resume_startup", "store/maze"), "store/maze"),
    # the default job and the paper's set-up, each run alone on an idle machine (docs/notebook)
    Benchmark(
        "maze-default-run",
        ("benchmarks.generation_split", "store/timing/maze"),
        "store/timing/maze",
    ),
    Benchmark(
        "maze-paper-run",
        ("benchmarks.generation_split", "store/timing/maze-paper"),
        "store/timing/maze-paper",
    ),
    Benchmark("ant-run", ("benchmarks.generation_split", "store/ant-100"), "store/ant-100"),
    Benchmark("kuka-run", ("benchmarks.generation_split", "store/kuka-100"), "store/kuka-100"),
]


def block(name: str, command: str, output: str) -> str:
    today = datetime.date.today().isoformat()
    return (
        f"<!-- benchmark: {name} -->\n"
        f"```text\n$ {command}    # {today}\n{output.rstrip()}\n```\n"
        f"<!-- /benchmark: {name} -->"
    )


def write(doc: str, name: str, text: str) -> str:
    pattern = re.compile(
        rf"<!-- benchmark: {re.escape(name)} -->.*?<!-- /benchmark: {re.escape(name)} -->",
        re.DOTALL,
    )
    if pattern.search(doc):
        return pattern.sub(lambda _: text, doc)
    return f"{doc.rstrip()}\n\n## {name}\n\n{text}\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = [b.name for b in BENCHMARKS]
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"some of: {', '.join(names)}")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and stop")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    unknown = sorted(set(args.names) - set(names))
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(names)}")
    if args.list:
        for b in BENCHMARKS:
            print(f"{b.name:16} python -m {' '.join(b.args)}")
        return
    chosen = [b for b in BENCHMARKS if not args.names or b.name in args.names]
    failed = []
    for bench in chosen:
        command = f"python -m {' '.join(bench.args)}"
        if bench.needs and not (ROOT / bench.needs).exists():
            print(f"== {bench.name}: skipped, {bench.needs} is absent", flush=True)
            continue
        print(f"== {bench.name}: {command}", flush=True)
        run = subprocess.run(
            [sys.executable, "-m", *bench.args], cwd=ROOT, capture_output=True, text=True
        )
        print(run.stdout, end="", flush=True)
        if run.returncode != 0:
            print(run.stderr, file=sys.stderr)
            failed.append(bench.name)
            continue
        if not args.no_write:
            # read and written per benchmark, so an interrupted run keeps what finished
            DOC.write_text(
                write(DOC.read_text(), bench.name, block(bench.name, command, run.stdout))
            )
    if failed:
        sys.exit(f"failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
