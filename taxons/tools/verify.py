"""Checking a store whole: ``taxons verify STORE``.

What a run's own reads check as they go (checksums of the chunks they meet, the datasets
being there) is checked here for the whole store at once, with what only a full look can see:

- every chunk of every dataset reads (Fletcher-32 checksums, object headers);
- the lengths agree: every history column has one row per complete generation, numbered
  0, 1, ...; the archive's columns have the same number of rows, at least as many as the
  last generation's ``archive_size``, archived in generation order; the shapes are the job's;
- the values are possible: parameters finite and within the environment's limits, ground
  truth within its bounds (what catches damage in a store written without checksums);
- the checkpoint agrees with the archive: its generation, archive size, population and latent
  codes, and its autoencoder file loads;
- with ``replay``, that many archived policies drawn at random (seeded) are run again and must
  give their stored frame and position bit for bit.

The check only reads: it never changes the store, and it may run beside a live run (whose
rows past the last complete generation it leaves alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from taxons.core.job import Job, JobError
from taxons.core.methods import descriptor_dim
from taxons.envs.environment import FRAME_SHAPE
from taxons.envs.extras import extra
from taxons.io.checkpoint import (
    CHECKPOINT_DIR,
    CheckpointError,
    MissingCheckpointError,
    load_autoencoder,
    load_checkpoint,
)
from taxons.io.store import ARCHIVE_FIELDS, ATTRIBUTES_DIGEST, Store, damaged_attributes

__all__ = ["Verdict", "verify_store"]


@dataclass
class Verdict:
    """What :func:`verify_store` found.

    Attributes:
        problems: one line per problem; empty when the store is whole.
        notes: what was not checked and why (no checksums, no checkpoint yet).
        generations: complete generations in the store.
        policies: archived policies of those generations.
        replayed: archived policies replayed.
    """

    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    generations: int = 0
    policies: int = 0
    replayed: int = 0


def verify_store(path: str | Path, *, replay: int = 0, seed: int = 0) -> Verdict:
    """Checks the store at ``path`` (see the module's docstring).

    Args:
        path: the store directory.
        replay: archived policies to run again (0: none).
        seed: seeds the draw of the policies to replay.

    Raises:
        StoreError: the store cannot be opened at all (not a store, not HDF5, another format).
    """
    path = Path(path)
    verdict = Verdict()
    read = _read(path, verdict)
    if read is None:
        return verdict
    verdict.generations, verdict.policies = read.generations, len(read.archive["params"])
    _check_shapes(read, verdict.problems, f"{path}")
    _check_values(read, verdict.problems, f"{path}")
    _check_checkpoint(path, read, verdict)
    n = verdict.policies
    if replay and n and not verdict.problems:
        verdict.replayed = _replay(path, read.archive, min(replay, n), seed, verdict.problems)
    return verdict


@dataclass
class _Read:
    """What the checks after the chunks' own read of a store look at."""

    job: Job
    history: dict[str, np.ndarray]
    archive: dict[str, np.ndarray]
    generations: int
    rows: dict[str, int]
    buffer_shape: tuple[int, ...]
    bounds: np.ndarray
    param_count: int


def _read(path: Path, verdict: Verdict) -> _Read | None:
    """Reads every chunk and the root attributes' seals; then, where nothing is damaged,
    what the other checks need (None where something is, or the job does not parse)."""
    with Store.open(path, check_attributes=False) as store:
        verdict.problems += damaged_attributes(store.file)
        if ATTRIBUTES_DIGEST not in store.file.attrs:
            verdict.notes.append(
                "the root attributes (job text, environment, ...) have no checksums "
                "(written before they were kept)"
            )
        verdict.problems += store.damaged()
        unchecked = store.unchecked()
        if unchecked:
            verdict.notes.append(
                f"{len(unchecked)} of {len(Store.DATASETS)} datasets have no checksums (written "
                "by an older taxons): damage to their data shows only as impossible values"
            )
        if verdict.problems:
            return None  # the rest would read the damaged chunks again
        try:
            job = store.job
        except JobError as exc:
            verdict.problems.append(f"{store.file.filename}: the job attribute: {exc}")
            return None
        return _Read(
            job=job,
            history=store.history(),
            archive=store.archive(),
            generations=store.generations_done,
            rows={name: store.shape(f"archive/{name}")[0] for name in ARCHIVE_FIELDS},
            buffer_shape=store.shape("buffer/frames"),
            bounds=store.bounds,
            param_count=store.param_count,
        )


def _check_shapes(read: _Read, problems: list[str], where: str) -> None:
    """The columns' lengths and orders, and each row's shape against the job's."""
    history, archive, g, rows = read.history, read.archive, read.generations, read.rows
    if history["generation"].tolist() != list(range(g)):
        problems.append(f"{where}: /history/generation is not 0, 1, ..., {g - 1}")
    if len(set(rows.values())) != 1:
        problems.append(f"{where}: the archive's columns differ in length: {rows}")
    n = len(archive["params"])
    if n > min(rows.values()):
        problems.append(f"{where}: history says {n} archived policies, the archive holds fewer")
    if g and np.any(np.diff(history["archive_size"]) < 0):
        problems.append(f"{where}: /history/archive_size decreases")
    gens = archive["generation"]
    if n and (np.any(np.diff(gens) < 0) or gens.min() < 0 or gens.max() >= g):
        problems.append(f"{where}: /archive/generation is not in generation order within 0-{g - 1}")
    job = read.job
    latent_dim = descriptor_dim(
        job.method, latent_dim=job.autoencoder.latent_dim, param_count=read.param_count
    )
    expected = {
        "params": (read.param_count,),
        "frames": FRAME_SHAPE,
        "latents": (latent_dim,),
        "positions": (2,),
    }
    for name, shape in expected.items():
        if archive[name].shape[1:] != shape:
            problems.append(
                f"{where}: /archive/{name} rows are {archive[name].shape[1:]}, the job's {shape}"
            )
    want_buffer = (2 * job.autoencoder.train_interval, job.search.population, *FRAME_SHAPE)
    if tuple(read.buffer_shape) != want_buffer:
        problems.append(
            f"{where}: /buffer/frames is {tuple(read.buffer_shape)}, the job's {want_buffer}"
        )


def _check_values(read: _Read, problems: list[str], where: str) -> None:
    """Parameters within the environment's limit, positions possible for its bounds."""
    spec = _environment(read.job).spec
    params, bounds = read.archive["params"], read.bounds
    n = len(params)
    if n and params.shape[1:] == (read.param_count,):
        bad = ~np.isfinite(params).all(axis=1) | (np.abs(params) > spec.param_limit).any(axis=1)
        if bad.any():
            first = np.flatnonzero(bad)
            problems.append(
                f"{where}: {bad.sum()} archived policies have parameters outside "
                f"[-{spec.param_limit:g}, {spec.param_limit:g}] (rows {_rows(first)})"
            )
    if n and np.isfinite(bounds).all():
        pos = read.archive["positions"]
        span = bounds[:, 1] - bounds[:, 0]
        lo, hi = bounds[:, 0] - span, bounds[:, 1] + span  # a robot may leave the bounds a little
        out = ~(np.isfinite(pos).all(axis=1) & (pos >= lo).all(axis=1) & (pos <= hi).all(axis=1))
        if out.any():
            problems.append(
                f"{where}: {out.sum()} archived positions are impossible for the environment "
                f"(rows {_rows(np.flatnonzero(out))})"
            )


def _check_checkpoint(path: Path, read: _Read, verdict: Verdict) -> None:
    """The checkpoint against the archive: its generation, size, codes, population and
    autoencoder file."""
    problems, where, g = verdict.problems, f"{path}", read.generations
    directory = path / CHECKPOINT_DIR
    try:
        c = load_checkpoint(directory)
    except MissingCheckpointError:
        if g:
            problems.append(f"{where}: {g} generations but no checkpoint")
        else:
            verdict.notes.append("no checkpoint yet (stopped before its first generation)")
        return
    except CheckpointError as exc:
        problems.append(str(exc))
        return
    sizes, job = read.history["archive_size"], read.job
    if c.generation > g:
        problems.append(
            f"{where}: the checkpoint is at generation {c.generation}, the store holds {g}"
        )
    elif c.generation and c.archive_size != int(sizes[c.generation - 1]):
        problems.append(
            f"{where}: the checkpoint has {c.archive_size} archived policies, the history "
            f"{int(sizes[c.generation - 1])} at its generation"
        )
    elif c.generation == g and not np.array_equal(
        c.latents, read.archive["latents"][: c.archive_size], equal_nan=True
    ):
        problems.append(f"{where}: the checkpoint's latent codes differ from the archive's")
    if c.population.shape != (job.search.population, read.param_count):
        problems.append(
            f"{where}: the checkpoint's population is {c.population.shape}, the job's "
            f"{(job.search.population, read.param_count)}"
        )
    try:
        load_autoencoder(directory, c.autoencoder_file, c.autoencoder_sha256)
    except CheckpointError as exc:
        problems.append(str(exc))


def _environment(job):
    from taxons.envs.registry import make_environment

    return make_environment(job.environment.name, job.environment.options, stored=True)


def _replay(path: Path, archive: dict, count: int, seed: int, problems: list[str]) -> int:
    from taxons.tools.repertoire import Repertoire

    rep = Repertoire(path)
    chosen = np.sort(np.random.default_rng(seed).choice(len(archive["params"]), count, False))
    differ = []
    for index in chosen:
        position, frame, _ = rep.replay(int(index))
        same = np.array_equal(frame, archive["frames"][index]) and np.array_equal(
            position, archive["positions"][index], equal_nan=True
        )
        if not same:
            differ.append(int(index))
    close = extra(rep.environment, "close")
    if close is not None:
        close()
    if differ:
        problems.append(
            f"{path}: {len(differ)} of {count} replayed policies differ from their stored "
            f"outcome (rows {_rows(np.array(differ))})"
        )
    return count


def _rows(indices: np.ndarray, shown: int = 5) -> str:
    text = ", ".join(str(int(i)) for i in indices[:shown])
    return text + (f", ... ({len(indices)} in all)" if len(indices) > shown else "")
