"""``taxons reproduce``: run a committed run digest's job again and compare bit for bit.

A digest (:mod:`taxons.io.digest`) keeps its run's job, its coverage and archive-size histories
and its archive's positions and generations. Running the job again with the seed and torch
thread count the digest records gives the same bits on a machine like the one that made it.
On another CPU, the simulators still agree (NS on the maze reproduces across machines), but
anything the autoencoder touches may drift once torch's kernels sum in another order; the
comparison then names the first generation that differs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taxons.core.config import MAX_THREADS
from taxons.core.job import Job, parse_job
from taxons.io.digest import DigestError, RunResult, load_digest
from taxons.util.provenance import PACKAGES
from taxons.util.provenance import describe as describe_provenance

__all__ = [
    "Comparison",
    "Reproduction",
    "compare_runs",
    "platform_difference",
    "recorded_threads",
    "reproduction",
]


@dataclass(frozen=True)
class Reproduction:
    """What running a digest again takes: its job (its budget cut to the generations
    compared), the torch threads to pin, and the digest itself."""

    job: Job
    threads: int
    digest: RunResult


def reproduction(
    path: Path, *, generations: int | None = None, threads: int | None = None
) -> Reproduction:
    """Reads the run digest at ``path`` for running it again: over ``generations`` (default:
    all it holds) with ``threads`` torch threads (default: the count it records, else 1, as
    campaigns run).

    Raises:
        DigestError: not a readable digest. JobError: its job does not parse.
        ValueError: ``generations`` beyond what it holds.
    """
    recorded = load_digest(path)
    job = parse_job(recorded.job_toml, f"{path} (job field)")
    if generations is not None and generations > recorded.generations:
        raise ValueError(f"--generations {generations}: the digest holds {recorded.generations}")
    job = job.with_overrides(generations=generations or recorded.generations)
    return Reproduction(
        job=job, threads=threads or recorded_threads(recorded) or 1, digest=recorded
    )


@dataclass(frozen=True)
class Comparison:
    """How a run made again compares with its digest over ``generations`` generations."""

    generations: int
    #: the first generation (0-based) whose archive size, coverage or archived policies'
    #: positions differ; ``None`` when every bit agrees
    diverged_at: int | None
    #: the first archive row that differs, where the archive differs
    row: int | None
    #: final coverage of each over the compared generations (%)
    coverage: tuple[float, float]

    @property
    def identical(self) -> bool:
        return self.diverged_at is None

    def describe(self) -> str:
        ours, theirs = self.coverage
        if self.identical:
            return f"bit-identical over {self.generations} generations (coverage {ours:.2f} %)"
        where = f" (archive row {self.row})" if self.row is not None else ""
        return (
            f"diverges at generation {self.diverged_at}{where}; after {self.generations} "
            f"generations coverage {ours:.2f} % against the digest's {theirs:.2f} %"
        )


def recorded_threads(run: RunResult) -> int | None:
    """The torch thread count of the digest's first session, if it recorded one.

    Raises:
        DigestError: the count is not a whole number from 1 to :data:`MAX_THREADS` (a digest
            is input: 100000 had started as many threads and crashed the machine's forks).
    """
    sessions = json.loads(run.provenance or "[]")
    if not sessions or "torch_threads" not in sessions[0]:
        return None
    threads = sessions[0]["torch_threads"]
    if not isinstance(threads, int) or isinstance(threads, bool) or not 1 <= threads <= MAX_THREADS:
        raise DigestError(
            f"{run.store}: run digest field 'provenance': torch_threads {threads!r} is not a "
            f"thread count from 1 to {MAX_THREADS}"
        )
    return threads


def compare_runs(again: RunResult, digest: RunResult) -> Comparison:
    """Compares ``again`` with ``digest`` over the generations ``again`` ran (at most the
    digest's): history rows, then the archive rows archived in those generations.

    Raises:
        ValueError: ``again`` ran more generations than the digest holds.
    """
    n = again.generations
    if n > digest.generations:
        raise ValueError(f"ran {n} generations, the digest holds {digest.generations}")
    first: list[int] = []
    for name in ("archive_size", "coverage"):
        ours, theirs = getattr(again, name)[:n], getattr(digest, name)[:n]
        # NaN == NaN here: a run without ground truth has NaN coverage throughout
        same = (ours == theirs) | (np.isnan(ours) & np.isnan(theirs))
        if not same.all():
            first.append(int(np.argmin(same)))
    rows = len(again.positions)
    theirs_rows = int(np.sum(digest.archive_generation < n))
    row = None
    common = min(rows, theirs_rows)
    same_rows = np.all(again.positions[:common] == digest.positions[:common], axis=1) & (
        again.archive_generation[:common] == digest.archive_generation[:common]
    )
    if not same_rows.all():
        row = int(np.argmin(same_rows))
    elif rows != theirs_rows:
        row = common
    if row is not None:
        generations = [again.archive_generation, digest.archive_generation]
        first.append(int(min(g[row] for g in generations if row < len(g))))
    coverage = (float(again.coverage[n - 1]), float(digest.coverage[n - 1]))
    return Comparison(
        generations=n, diverged_at=min(first) if first else None, row=row, coverage=coverage
    )


#: what a session record names that can change a run's bits (taxons' own version aside: a
#: digest is reproduced by the code that reads it)
_BIT_KEYS = ("cpu", "cpu_flags", "torch_cpu_capability", "torch_threads", "machine") + tuple(
    name for name in PACKAGES if name != "taxons"
)


def platform_difference(again: RunResult, digest: RunResult) -> str:
    """Why ``again`` may differ from ``digest``, in one sentence for a reader: the platform
    that made the digest against the one that ran ``again`` (their first sessions' records),
    where anything that can change the bits differs; else that they agree, or that the digest
    recorded none.

    A divergence on another CPU or with other packages is expected wherever the autoencoder
    takes part (docs/reproducing.md); on the same platform it is a defect.
    """
    theirs = json.loads(digest.provenance or "[]")
    ours = json.loads(again.provenance or "[]")
    if not theirs:
        return (
            "the digest does not record what it ran on (it was made before taxons recorded "
            "it), so another CPU's kernels cannot be told from a defect (docs/reproducing.md)"
        )
    theirs, ours = theirs[0], (ours[0] if ours else {})
    differ = [key for key in _BIT_KEYS if theirs.get(key) != ours.get(key)]
    if not differ:
        return (
            "the digest was made on this platform (the same CPU, kernels, torch threads and "
            "packages): a divergence here is a defect, please report it"
        )
    return (
        f"the digest was made on another platform ({', '.join(differ)} "
        f"{'differs' if len(differ) == 1 else 'differ'}): "
        f"{describe_provenance(theirs)}; this run: {describe_provenance(ours)}; torch's "
        "kernels sum in another order there, so anything the autoencoder touches may drift "
        "(docs/reproducing.md)"
    )
