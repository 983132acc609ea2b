"""Run digests: what a results directory keeps of a run, in place of its store.

A digest (``GROUP-METHOD-seed-S.run.npz``, a compressed npz of plain arrays, no pickle) holds
all that a report reads from a store: the coverage and archive-size histories, the archive's
positions and the generation each entered, the coverage bounds and grid, the job's text and
the sessions' platform records. About 45 KB for a full maze run, whose store is 170 MB.

A digest is input like a job file: :func:`load_digest` checks every field (type, shape, range)
and the fields against each other (lengths, the job text's own name, method, seed and
environment) and refuses a damaged or crafted one in one line naming the file and the field.
:data:`DIGEST_VERSION` is bumped when the fields change; a digest of another version is refused
by name.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from taxons.core.config import MAX_THREADS
from taxons.core.job import JobError, parse_job
from taxons.core.methods import METHODS
from taxons.io.store import Store

__all__ = [
    "DIGEST_SUFFIX",
    "DIGEST_VERSION",
    "DigestError",
    "RunResult",
    "is_digest",
    "load_digest",
    "load_digests",
    "load_run",
    "save_digest",
]

#: The file name ending of a run digest.
DIGEST_SUFFIX = ".run.npz"
#: Bumped when a digest's fields change; an older taxons refuses a newer digest by name.
DIGEST_VERSION = 1


class DigestError(ValueError):
    """A run digest that cannot be read: damaged, not a digest, or from a newer taxons."""


@dataclass
class RunResult:
    """What a report reads of one run: from its store, or from its digest."""

    store: Path
    group: str
    environment: str
    method: str
    seed: int
    archive_size: np.ndarray
    coverage: np.ndarray
    positions: np.ndarray
    archive_generation: np.ndarray
    bounds: np.ndarray
    grid: int
    job_toml: str = ""
    #: the store's session records as JSON (:attr:`taxons.io.store.Store.provenance`); ``"[]"``
    #: for a run recorded before taxons kept them
    provenance: str = "[]"

    @property
    def generations(self) -> int:
        return len(self.coverage)

    @property
    def digest_name(self) -> str:
        return f"{self.group}-{self.method}-seed-{self.seed}{DIGEST_SUFFIX}"

    def cut(self, generations: int) -> RunResult:
        """This run as it stood after its first ``generations``: its history cut there, its
        archive the policies that entered before it. The run itself is left as it is.

        Raises:
            DigestError: the run has fewer generations than ``generations``.
        """
        if generations > self.generations:
            raise DigestError(
                f"{self.store}: {self.generations} generations, fewer than the {generations} asked"
            )
        kept = self.archive_generation < generations
        return replace(
            self,
            archive_size=self.archive_size[:generations],
            coverage=self.coverage[:generations],
            positions=self.positions[kept],
            archive_generation=self.archive_generation[kept],
        )


def is_digest(path: Path) -> bool:
    """Whether ``path`` is named as a run digest."""
    return path.name.endswith(DIGEST_SUFFIX)


def save_digest(run: RunResult, path: Path) -> None:
    """Writes ``run``'s digest to ``path`` (compressed npz; replaced atomically)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(
            f,
            version=np.int64(DIGEST_VERSION),
            group=np.str_(run.group),
            environment=np.str_(run.environment),
            method=np.str_(run.method),
            seed=np.int64(run.seed),
            archive_size=run.archive_size,
            coverage=run.coverage,
            positions=run.positions,
            archive_generation=run.archive_generation,
            bounds=run.bounds,
            grid=np.int64(run.grid),
            job=np.str_(run.job_toml),
            provenance=np.str_(run.provenance),
        )
    tmp.replace(path)


def load_digest(path: Path) -> RunResult:
    """The :class:`RunResult` saved in a run digest, exactly as its store gave it.

    Raises:
        DigestError: the file is not a digest this taxons can read (the message says why).
    """
    path = Path(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not hasattr(loaded, "files"):  # a bare .npy array, not an archive of fields
            raise ValueError("one array, not a digest's fields")
        with loaded as d:
            fields = {name: d[name] for name in d.files}
    except (
        OSError,
        ValueError,
        EOFError,
        NotImplementedError,
        zipfile.BadZipFile,
        zlib.error,
    ) as exc:
        # a damaged zip: numpy and zipfile raise whatever they met
        raise DigestError(f"{path}: not a readable run digest ({exc})") from None
    return _digest_result(path, fields)


#: the most coverage-grid cells a side a digest may claim (the jobs' own bound)
MAX_GRID = 1000


def _digest_result(path: Path, fields: dict[str, np.ndarray]) -> RunResult:
    """A digest's fields checked one by one (type, shape, range) and against each other (the
    lengths, the job text's own name, method, seed and environment), as a :class:`RunResult`.

    A digest is input like a job file: a damaged or crafted one is refused here, in one line
    naming the file and the field, never passed on to fail later in a figure or a run.
    """
    f = _Fields(path, fields)
    version = f.get("version")
    if version.shape != () or version.dtype.kind not in "iu" or int(version) != DIGEST_VERSION:
        shown = int(version) if version.shape == () and version.dtype.kind in "iu" else "?"
        raise DigestError(
            f"{path}: run digest version {shown}, this taxons reads version {DIGEST_VERSION}"
        )
    group, environment, method = f.text("group"), f.text("environment"), f.text("method")
    for name, value in (("group", group), ("environment", environment), ("method", method)):
        if not value or "\n" in value or len(value) > 200:
            raise f.bad(name, "expected a short non-empty name")
    if method not in METHODS:
        raise f.bad("method", f"{method!r} is not one of {', '.join(METHODS)}")
    seed = f.integer("seed", 0, 2**32 - 1)
    grid = f.integer("grid", 1, MAX_GRID)
    archive_size, coverage = _checked_history(f)
    n, g = int(archive_size[-1]), len(coverage)
    positions, archive_generation, bounds = _checked_archive(f, n, g)
    job_toml, provenance = f.text("job"), f.text("provenance", "[]")
    _check_provenance(f, provenance)
    try:
        job = parse_job(job_toml, f"{path} (job field)")
    except JobError as exc:
        raise f.bad("job", str(exc)) from None
    for name, theirs, ours in (
        ("group", job.name, group),
        ("method", job.method, method),
        ("seed", job.seed, seed),
        ("environment", job.environment.name, environment),
    ):
        if theirs != ours:
            raise f.bad(name, f"{ours!r}, its job text says {theirs!r}")
    return RunResult(
        store=path,
        group=group,
        environment=environment,
        method=method,
        seed=seed,
        archive_size=archive_size,
        coverage=coverage,
        positions=positions,
        archive_generation=archive_generation,
        bounds=bounds,
        grid=grid,
        job_toml=job_toml,
        provenance=provenance,
    )


class _Fields:
    """A digest's fields, read with their type checked; each refusal one line naming the
    file and the field."""

    def __init__(self, path: Path, fields: dict[str, np.ndarray]):
        self.path, self.fields = path, fields

    def bad(self, name: str, why: str) -> DigestError:
        return DigestError(f"{self.path}: run digest field {name!r}: {why}")

    def get(self, name: str) -> np.ndarray:
        if name not in self.fields:
            raise DigestError(f"{self.path}: run digest without its {name!r} field")
        return self.fields[name]

    def integer(self, name: str, low: int, high: int | None = None) -> int:
        value = self.get(name)
        if value.shape != () or value.dtype.kind not in "iu":
            raise self.bad(name, f"expected an integer, found {value.dtype} of shape {value.shape}")
        number = int(value)
        if number < low or (high is not None and number > high):
            raise self.bad(name, f"{number} is out of range ({low} to {high if high else 'any'})")
        return number

    def text(self, name: str, default: str | None = None) -> str:
        if name not in self.fields and default is not None:
            return default
        value = self.get(name)
        if value.shape != () or value.dtype.kind != "U":
            raise self.bad(name, f"expected a string, found {value.dtype} of shape {value.shape}")
        return str(value)

    def array(self, name: str, kinds: str, ndim: int) -> np.ndarray:
        value = self.get(name)
        if value.dtype.kind not in kinds or value.ndim != ndim:
            raise self.bad(
                name, f"expected a {ndim}-D numeric array, found {value.dtype} {value.shape}"
            )
        return value


def _checked_history(f: _Fields) -> tuple[np.ndarray, np.ndarray]:
    """The archive sizes and coverage, one per generation, at least one."""
    archive_size = f.array("archive_size", "iu", 1)
    coverage = f.array("coverage", "f", 1)
    g = len(coverage)
    if g == 0:
        raise f.bad("coverage", "no generation")
    if len(archive_size) != g:
        raise f.bad("archive_size", f"{len(archive_size)} generations, the coverage has {g}")
    if (archive_size < 0).any() or (np.diff(archive_size) < 0).any():
        raise f.bad("archive_size", "not a non-decreasing count")
    if not np.isfinite(coverage).all() or (coverage < 0).any() or (coverage > 100).any():
        raise f.bad("coverage", "values outside 0-100 %")
    return archive_size, coverage


def _checked_archive(f: _Fields, n: int, g: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``n`` archived positions and their generations (of ``g``), and the bounds."""
    positions = f.array("positions", "f", 2)
    archive_generation = f.array("archive_generation", "iu", 1)
    bounds = f.array("bounds", "f", 2)
    if positions.shape != (n, 2):
        raise f.bad("positions", f"shape {positions.shape}, the archive holds ({n}, 2)")
    if archive_generation.shape != (n,):
        raise f.bad("archive_generation", f"{archive_generation.shape[0]} rows, the archive {n}")
    if n and (
        archive_generation.min() < 0
        or archive_generation.max() >= g
        or (np.diff(archive_generation) < 0).any()
    ):
        raise f.bad("archive_generation", f"not generations 0 to {g - 1} in archiving order")
    if bounds.shape != (2, 2):
        raise f.bad("bounds", f"shape {bounds.shape}, expected (2, 2)")
    if np.isfinite(bounds).all():
        if not (bounds[:, 0] < bounds[:, 1]).all():
            raise f.bad("bounds", "each lower bound must be below its upper one")
        if not np.isfinite(positions).all():
            raise f.bad("positions", "not finite")
    elif not np.isnan(bounds).all():
        raise f.bad("bounds", "partly NaN (an environment without ground truth has all NaN)")
    return positions, archive_generation, bounds


def _check_provenance(f: _Fields, provenance: str) -> None:
    """The session records: a JSON list of objects, each thread count from 1 to the most a
    run may ask for."""
    try:
        sessions = json.loads(provenance)
    except ValueError as exc:
        raise f.bad("provenance", f"not JSON ({exc})") from None
    if not isinstance(sessions, list) or not all(isinstance(x, dict) for x in sessions):
        raise f.bad("provenance", "expected a list of session records")
    for session in sessions:
        threads = session.get("torch_threads", 1)
        if not isinstance(threads, int) or isinstance(threads, bool):
            raise f.bad("provenance", f"torch_threads {threads!r} is not a thread count")
        if not 1 <= threads <= MAX_THREADS:
            # reproduce pins the count it records: 100000 had started as many threads
            raise f.bad(
                "provenance",
                f"torch_threads {threads} is not a thread count from 1 to {MAX_THREADS}",
            )


def load_digests(paths: list[Path]) -> list[RunResult]:
    """Every run digest at or under ``paths`` (a digest, or a directory holding them, such as
    a report's ``runs/``), read.

    Raises:
        DigestError: a path does not exist or holds no digest, or a digest cannot be read.
    """
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            digests = sorted(path.rglob(f"*{DIGEST_SUFFIX}"))
            if not digests:
                raise DigestError(f"{path}: no run digest (*{DIGEST_SUFFIX}) under it")
        elif path.is_file():
            digests = [path]
        else:
            raise DigestError(f"{path}: no such run digest or directory")
        found += digests
    return [load_digest(p) for p in dict.fromkeys(found)]


def load_run(path: Path) -> RunResult:
    """What the report reads of one run, from its store or its digest.

    Raises:
        StoreError: the store cannot be read.
        DigestError: the digest cannot be read.
    """
    if is_digest(Path(path)):
        return load_digest(path)
    with Store.open(path) as store:
        job, identity = store.job, store.identity
        history = store.history()
        archive = store.archive()
        return RunResult(
            store=path,
            group=job.name,
            environment=str(identity["environment"]),
            method=str(identity["method"]),
            seed=int(identity["seed"]),
            archive_size=history["archive_size"],
            coverage=history["coverage"],
            positions=archive["positions"],
            archive_generation=archive["generation"],
            bounds=store.bounds,
            grid=job.coverage.grid,
            job_toml=store.job_text,
            provenance=json.dumps(store.provenance),
        )
