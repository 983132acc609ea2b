"""A run's session: starting or resuming it, stepping it, stopping it.

The search (:mod:`taxons.core.search`) is pure; this module puts it between the disk and the
evaluator pool. It owns the order that makes every kill safe, one generation at a time:

1. the search steps (nothing is written);
2. the store appends the generation and fsyncs (:meth:`taxons.io.store.Store.append`);
3. the checkpoint is written: a new autoencoder file first when the network trained since
   the last one, then ``state.npz`` pointing at it, then older autoencoder files removed.

A kill between 2 and 3 leaves a checkpoint one generation behind the store, which
:meth:`Store.reopen <taxons.io.store.Store.reopen>` cuts back to on resume.

Every problem a user can cause or meet (a bad job, a store in use or damaged, a failed pool,
a full disk) is a :class:`RunError` with the one-line message and the exit code that the CLI
gives (:mod:`taxons.run.validation` checks a job before anything is written); benchmarks and
tests drive runs through the same entry points: :func:`open_run` (or
:func:`~taxons.run.validation.validate` and :func:`start_run`), :func:`resume_run` and
:meth:`Run.execute`.

:func:`run_session` is the one driver of a session around them: the job's evaluator pool, the
run's recording, the loop until the budget or a stop request, and the errors on the way out
as :class:`RunError`. ``taxons start`` / ``resume``, a campaign's run (a local child process
or a Ray actor) and scripts all run a session through it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from taxons.core.job import Job, JobError, parse_job
from taxons.core.records import Checkpoint, GenerationReport
from taxons.envs.environment import (
    Environment,
    EnvironmentSpec,
)
from taxons.io.checkpoint import (
    CHECKPOINT_DIR,
    CheckpointError,
    MissingCheckpointError,
    checkpoint_bytes,
    file_sha256,
    load_autoencoder,
    load_checkpoint,
    remove_stale_autoencoders,
    save_autoencoder,
    save_checkpoint,
)
from taxons.io.space import DiskFullError, require_free
from taxons.io.store import ARCHIVE_FILE, Store, StoreError, StoreLock, StoreSchema
from taxons.run.pool import EvaluatorPool, PoolError
from taxons.run.ray_pool import RayEvaluatorPool
from taxons.run.validation import RunError, validate
from taxons.util.faults import fault_point
from taxons.util.provenance import session_provenance

# the search (and torch with it) is imported where a run is built: validating a job, the
# errors and `taxons status` or a campaign's parent then start in a fraction of a second
if TYPE_CHECKING:
    from taxons.core.search import Search, SearchState

__all__ = [
    "WORKER_TIMEOUT",
    "Run",
    "RunComplete",
    "SessionEnd",
    "make_pool",
    "open_run",
    "recorder_for",
    "resume_run",
    "run_session",
    "start_run",
    "store_schema",
]

#: seconds a population's evaluation may take, once the workers are up, before hung workers
#: are replaced
WORKER_TIMEOUT = 600.0



def _stopped_by(exc: PoolError | OSError, path: Path) -> RunError:
    """The one-line error of a run stopped by ``exc`` (its evaluators lost, its disk full, a
    write failed), saying that the store keeps every checkpointed generation and how to go on.

    A full disk found before writing leaves the store whole; any other failed write may have
    left it mid-write (``abrupt``: closed without its last flush).
    """
    kept = "the store keeps every checkpointed generation"
    if isinstance(exc, PoolError):
        return RunError(f"{exc}; {kept}: 'taxons resume {path}' continues", code=1)
    if isinstance(exc, DiskFullError):
        return RunError(f"{exc}; {kept}: free space, then 'taxons resume {path}'", code=1)
    return RunError(
        f"writing {path} failed: {exc}; {kept}: free space or fix the cause, then "
        f"'taxons resume {path}'",
        code=1,
        abrupt=True,
    )


class RunComplete(Exception):
    """:func:`resume_run` on a run that has already done its budget."""

    def __init__(self, path: Path, generations: int):
        super().__init__(
            f"{path}: the run is complete ({generations} generations); "
            "use --generations to extend it"
        )
        self.generations = generations




@dataclass
class Run:
    """An open run: its store (locked for writing) and its search's state.

    Built by :func:`start_run` or :func:`resume_run`; close it (or use it as a context
    manager) to release the store.

    Attributes:
        job: the job, with this session's overrides.
        environment: the job's environment, built in this process.
        store: the run's store, open for writing.
        state: the search's state, advanced by :meth:`execute`.
        started_at: generations done when this session began.
        restarted: a store stopped before its first checkpoint, begun again by resume.
    """

    job: Job
    environment: Environment
    store: Store
    state: SearchState
    started_at: int = 0
    restarted: bool = False
    search: Search | None = field(default=None, init=False)
    _saved_autoencoder: str | None = field(default=None, init=False)
    _autoencoder_sha256: str = field(default="", init=False)
    _checkpointed: int = field(default=-1, init=False)
    #: bytes the next checkpoint may write (checkpoint_bytes: the state grows by a
    #: generation's codes within its margin), measured again after a new autoencoder file
    _autoencoder_bytes: int | None = field(default=None, init=False)

    @property
    def path(self) -> Path:
        return self.store.path

    @property
    def checkpoint_dir(self) -> Path:
        return self.store.path / CHECKPOINT_DIR

    def execute(
        self,
        pool,
        *,
        on_generation: Callable[[GenerationReport], None] | None = None,
        should_stop: Callable[[], bool] = lambda: False,
        generations: int | None = None,
    ) -> bool:
        """Runs generations on ``pool`` until the job's budget is done or ``should_stop()``
        says so between two generations; the last generation is always checkpointed.

        Args:
            pool: evaluates populations (``evaluate``) and counts worker faults (``faults``,
                set here to the run's count so far).
            on_generation: called after each generation is stored and checkpointed.
            should_stop: asked before each generation.
            generations: stop once this many are done in total (None: the job's budget, which
                it must not exceed). A later call goes on exactly where this one stopped.

        Returns:
            True when the budget is done.

        Raises:
            RunError: the pool failed (code 1), or a write failed (code 1, abrupt).
        """
        budget = self.job.generations if generations is None else generations
        if budget > self.job.generations:
            raise ValueError(
                f"generations={budget}: more than the job's budget of {self.job.generations}"
            )
        pool.faults = self.state.faults
        from taxons.core.search import Search

        self.search = search = Search.from_job(
            self.job,
            spec=self.environment.spec,
            state=self.state,
            evaluate=pool.evaluate,
            initial_params=self.environment.initial_params,
            faults=lambda: pool.faults,
        )
        every = self.job.checkpoint_interval
        try:
            while self.state.generation < budget and not should_stop():
                # before the generation runs: a disk that cannot take its write and the
                # checkpoint after it stops the run here, with every generation so far kept
                if self._autoencoder_bytes is None:  # measured once, and at each new file
                    self._autoencoder_bytes = checkpoint_bytes(self.checkpoint_dir)
                require_free(
                    self.path,
                    self.store.write_bound() + self._autoencoder_bytes,
                    f"generation {self.state.generation} (its write and checkpoint)",
                )
                record, report = search.step()
                self.store.append(record)
                self.state.faults = pool.faults
                if self.state.generation % every == 0:
                    self.store.note_checkpoint(self._checkpoint())
                if on_generation is not None:
                    on_generation(report)
            if self._checkpointed < self.state.generation:
                self._checkpoint()
            # the time of this call carried over, so that a later one's wall times go on
            self.state.elapsed = search.elapsed()
        except (PoolError, OSError) as exc:
            raise _stopped_by(exc, self.path) from None
        return self.state.generation >= self.job.generations

    def _checkpoint(self) -> float:
        """Writes the checkpoint of the generations done; returns the seconds it took."""
        start = time.perf_counter()
        fault_point("checkpoint", self.state.generation - 1)
        keep = self.state.autoencoder_file
        if keep != self._saved_autoencoder:
            # a new name, written before the checkpoint that points at it
            a = self.state.autoencoder
            _, self._autoencoder_sha256 = save_autoencoder(
                self.checkpoint_dir, a.trainings, a.state_dict()
            )
            self._saved_autoencoder = keep
            self._autoencoder_bytes = None  # a new file: its size is measured again
        checkpoint = (
            self.search.checkpoint()
            if self.search is not None
            else self.state.to_checkpoint(elapsed=self.state.elapsed, faults=self.state.faults)
        )
        checkpoint = replace(checkpoint, autoencoder_sha256=self._autoencoder_sha256)
        save_checkpoint(self.checkpoint_dir, checkpoint)
        remove_stale_autoencoders(self.checkpoint_dir, keep=keep)
        self._checkpointed = self.state.generation
        return time.perf_counter() - start

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def store_schema(job: Job, spec: EnvironmentSpec) -> StoreSchema:
    """How a store for ``job`` on an environment of ``spec`` is sized: descriptors as wide as
    the method's, a training buffer of two training intervals of populations."""
    from taxons.core.methods import descriptor_dim

    return StoreSchema(
        param_count=spec.param_count,
        descriptor_dim=descriptor_dim(
            job.method, latent_dim=job.autoencoder.latent_dim, param_count=spec.param_count
        ),
        population=job.search.population,
        buffer_slots=2 * job.autoencoder.train_interval,
        bounds=spec.bounds,
        job_text=job.to_toml(),
        seed=job.seed,
        environment=job.environment.name,
        method=job.method,
    )


def start_run(job: Job, environment: Environment, path: str | Path, *, force: bool = False) -> Run:
    """Creates the store of a new run and its generation-0 checkpoint (so that a run killed
    before its first generation resumes).

    Raises:
        RunError: the store exists (without ``force``), is in use, or cannot be created.
    """
    path = Path(path)
    from taxons.core.search import SearchState

    state = SearchState.fresh(job, environment.spec, environment.initial_params)
    try:
        store = Store.create(
            path,
            schema=store_schema(job, environment.spec),
            force=force,
            provenance=session_provenance(generation=0),
            space=_first_checkpoint_bytes(state),
        )
    except StoreError as exc:
        raise RunError(str(exc)) from None
    except DiskFullError as exc:
        raise RunError(f"{exc}; free space or pick another --store", code=1) from None
    except OSError as exc:
        raise RunError(f"{path}: cannot create the store: {exc.strerror or exc}") from None
    run = Run(job=job, environment=environment, store=store, state=state)
    try:
        run._checkpoint()
    except OSError as exc:
        store.close()
        raise RunError(f"{path}: cannot write the checkpoint: {exc.strerror or exc}") from None
    return run


def open_run(
    job: Job,
    path: str | Path,
    *,
    source: str,
    workers: int | None = None,
    address: str | None = None,
    force: bool = False,
    stored: bool = False,
) -> Run:
    """A new run of ``job`` at ``path``: checked before anything is written
    (:func:`~taxons.run.validation.validate`; ``source`` names the job in its messages,
    ``stored`` says it was read from a store or digest), then created (:func:`start_run`).
    How ``taxons start``, ``taxons reproduce`` and a campaign's runs begin, on either backend.

    Raises:
        RunError: the first problem found, before anything is written.
    """
    environment = validate(job, source, workers=workers, address=address, stored=stored)
    return start_run(job, environment, path, force=force)


def _first_checkpoint_bytes(state: SearchState) -> int:
    """What the checkpoints up to the first training write, at most: the network's tensors
    three times over (its weights and Adam's two moments), with the state's arrays."""

    def tensors(value) -> int:
        if isinstance(value, dict):
            return sum(tensors(v) for v in value.values())
        if isinstance(value, (list, tuple)):
            return sum(tensors(v) for v in value)
        return int(value.nbytes) if hasattr(value, "nbytes") else 0

    return 3 * tensors(state.autoencoder.state_dict()) + 2 * int(state.population.nbytes)


def resume_run(
    path: str | Path,
    *,
    generations: int | None = None,
    backend: str | None = None,
    address: str | None = None,
    workers: int | None = None,
) -> Run:
    """Opens the run in ``path`` to continue from its last checkpoint, exactly.

    A store stopped before its first checkpoint (no generation written) is begun again. The
    store is read whole before anything is written, so a damaged one stays as it was.

    Args:
        path: the run's store.
        generations: a new total budget (extends a finished run; at least what is done).
        backend, address: where evaluations run now (any backend resumes any run).
        workers: the evaluator processes asked for, for the memory check.

    Raises:
        RunComplete: the run has done its budget (the store is settled for readers).
        RunError: the store is in use, damaged or unreadable, or the job cannot run here.
    """
    path = Path(path)
    job, checkpoint = _stored_run(path, generations=generations, backend=backend, address=address)
    environment = validate(job, str(path), workers=workers, address=address, stored=True)
    if checkpoint is None:
        # stopped before its first checkpoint: nothing to keep, so begin it again
        run = start_run(job, environment, path, force=True)
        run.restarted = True
        return run
    _check_against_job(path / CHECKPOINT_DIR, checkpoint, job, environment.spec)
    store, autoencoder_state = _reopened(path, job, checkpoint)
    from taxons.core.search import SearchState

    try:
        state = SearchState.restored(
            job,
            checkpoint,
            autoencoder_state=autoencoder_state,
            archive_rows=store.archive(),
            buffered=store.buffer(range(checkpoint.last_training + 1, checkpoint.generation)),
        )
    except BaseException:
        store.close()
        raise
    run = Run(
        job=job, environment=environment, store=store, state=state, started_at=checkpoint.generation
    )
    run._saved_autoencoder = checkpoint.autoencoder_file
    # a checkpoint from before the digests were kept gets its file's now, once it has loaded
    run._autoencoder_sha256 = checkpoint.autoencoder_sha256 or file_sha256(
        path / CHECKPOINT_DIR / checkpoint.autoencoder_file
    )
    run._checkpointed = checkpoint.generation
    return run


def _stored_run(
    path: Path, *, generations: int | None, backend: str | None, address: str | None
) -> tuple[Job, Checkpoint | None]:
    """The stored run's job (with the new budget and backend) and its checkpoint (None for a
    store stopped before its first), read whole and checked before anything is written.

    Raises:
        RunError: the store is in use, damaged or unreadable, its checkpoint too, or the new
            budget is below what is done.
    """
    try:
        # before reading its checkpoint: a live run moves it on (and removes old files)
        StoreLock.check_free(path)
        with Store.open(path) as existing:
            job_text = existing.job_text
            empty = existing.generations_done == 0
            damage = existing.damaged()
        if damage:
            more = f" (and {len(damage) - 1} more)" if len(damage) > 1 else ""
            raise StoreError(f"{damage[0]}{more}; 'taxons verify {path}' lists every problem")
        job = parse_job(job_text, f"{path}/{ARCHIVE_FILE} (job attribute)")
        job = job.with_overrides(backend=backend, ray_address=address)
        try:
            checkpoint = load_checkpoint(path / CHECKPOINT_DIR)
        except MissingCheckpointError:
            if not empty:
                raise
            checkpoint = None
        if checkpoint is not None and generations is not None:
            if generations < checkpoint.generation:
                raise JobError(
                    f"--generations {generations}: the run already has {checkpoint.generation}"
                )
    except (StoreError, CheckpointError, JobError) as exc:
        raise RunError(str(exc)) from None
    return job.with_overrides(generations=generations), checkpoint


def _reopened(path: Path, job: Job, checkpoint: Checkpoint) -> tuple[Store, dict]:
    """The store opened to write on from ``checkpoint``, and the checkpoint's autoencoder.

    Raises:
        RunComplete: the checkpoint is at the budget (the store is settled for readers).
        RunError: the store or the autoencoder file is unusable, or the disk too full.
    """
    try:
        autoencoder_state = load_autoencoder(
            path / CHECKPOINT_DIR, checkpoint.autoencoder_file, checkpoint.autoencoder_sha256
        )
        if checkpoint.generation >= job.generations:
            Store.settle(path)
            raise RunComplete(path, checkpoint.generation)
        store = Store.reopen(
            path,
            generation=checkpoint.generation,
            archive_size=checkpoint.archive_size,
            latents=checkpoint.latents,
            job_toml=job.to_toml(),
            provenance=session_provenance(generation=checkpoint.generation),
        )
    except (StoreError, CheckpointError) as exc:
        raise RunError(str(exc)) from None
    except DiskFullError as exc:
        raise RunError(
            f"{exc}; the store is as it was: free space, then 'taxons resume {path}'", code=1
        ) from None
    except OSError as exc:
        raise RunError(
            f"{path}: cannot open the store for writing: {exc.strerror or exc}"
        ) from None
    return store, autoencoder_state


def _check_against_job(directory: Path, checkpoint, job: Job, spec: EnvironmentSpec) -> None:
    """The checkpoint's arrays against the job they will run: the population's shape, the
    codes' width and values. Before anything is written (a NaN code had overwritten the
    archive's and then failed the run).

    Raises:
        RunError: naming the state file and the field.
    """
    from taxons.core.methods import descriptor_dim
    from taxons.io.checkpoint import STATE_FILE

    where = directory / STATE_FILE
    want = (job.search.population, spec.param_count)
    if checkpoint.population.shape != want:
        raise RunError(
            f"{where}: damaged: population is {checkpoint.population.shape}, the job's is {want}"
        )
    width = descriptor_dim(job.method, latent_dim=job.autoencoder.latent_dim, param_count=want[1])
    if checkpoint.latents.shape[1] != width:
        raise RunError(
            f"{where}: damaged: latents are {checkpoint.latents.shape[1]} wide, "
            f"{job.method}'s descriptors {width}"
        )
    # rs archives at random, with no descriptor: its codes are NaN by design
    if job.method != "rs" and not np.isfinite(checkpoint.latents).all():
        raise RunError(f"{where}: damaged: latents are not finite")
    if checkpoint.generation > job.generations:
        raise RunError(
            f"{where}: generation {checkpoint.generation} is past the job's budget "
            f"({job.generations})"
        )


def make_pool(job: Job, *, workers: int | None = None, timeout: float = WORKER_TIMEOUT):
    """The evaluator pool of the job's backend: spawned local processes (``workers``, default
    one a core), or actors on the job's Ray cluster (``workers``, default one a CPU)."""
    options = {"environment": job.environment.name, "options": job.environment.options}
    if job.backend == "ray":
        return RayEvaluatorPool(
            **options, address=job.ray_address or None, workers=workers, timeout=timeout
        )
    return EvaluatorPool(**options, workers=workers, timeout=timeout)


@dataclass(frozen=True)
class SessionEnd:
    """How a session of a run ended.

    Attributes:
        finished: the job's budget is done (else a stop request ended the session).
        summary: the store's summary at the end (``generation``, ``evaluations``,
            ``archive_size``, ``coverage``).
    """

    finished: bool
    summary: dict


def run_session(
    run: Run,
    *,
    pool=None,
    workers: int | None = None,
    worker_timeout: float = WORKER_TIMEOUT,
    viewer: str | None = None,
    on_start: Callable[[object], None] | None = None,
    on_generation: Callable[[GenerationReport], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> SessionEnd:
    """Runs the open ``run`` until its budget is done or ``should_stop()`` says so between two
    generations, recording it into its store (``run.rrd``), then closes the run.

    Args:
        pool: evaluates the populations (an :class:`~taxons.run.pool.InProcessPool` in a
            script); it stays open. None builds the job's backend's pool (:func:`make_pool`,
            with ``workers`` and ``worker_timeout``), closed at the end.
        viewer: also stream the recording to a rerun viewer (``"spawn"`` or its URL).
        on_start: called with the pool once it is up, before the first generation (where
            the CLI installs its signal handlers: ``ray.init`` installs its own).
        on_generation: called after each generation is stored, checkpointed and recorded.

    Raises:
        RunError: the pool did not start or failed (code 1), a write failed (code 1,
            ``abrupt``: the process should exit without the interpreter's teardown), or the
            store refused a write (code 2). The store keeps every checkpointed generation.
    """
    from contextlib import nullcontext

    try:
        with (
            run,
            (
                nullcontext(pool)
                if pool is not None
                else make_pool(run.job, workers=workers, timeout=worker_timeout)
            ) as live,
        ):
            if on_start is not None:
                on_start(live)
            recorder = recorder_for(run, viewer=viewer)

            def each(report: GenerationReport) -> None:
                recorder.log(report, run.state.archive)
                if on_generation is not None:
                    on_generation(report)

            finished = run.execute(live, on_generation=each, should_stop=should_stop)
            recorder.close()
            return SessionEnd(finished=finished, summary=run.store.summary())
    except (PoolError, OSError) as exc:  # the pool's start, the recording's writer
        raise _stopped_by(exc, run.path) from None
    except StoreError as exc:
        raise RunError(str(exc)) from None




def recorder_for(run: Run, *, viewer: str | None = None):
    """The :class:`~taxons.io.recording.Recorder` of an open run: its store's recording, the
    map of its environment, its autoencoder's reconstructions where its method has one. A run
    resumed after a kill first gets its earlier recording closed (a footer written)."""
    from taxons.core.methods import METHODS
    from taxons.io.recording import Recorder, finalise_recordings

    if run.started_at:
        finalise_recordings(run.path)
    job = run.job
    return Recorder(
        store=run.path,
        run_id=run.store.run_id,
        environment=job.environment.name,
        bounds=run.environment.spec.bounds,
        grid=job.coverage.grid,
        viewer=viewer,
        reconstruct=(
            run.state.autoencoder.reconstruct if METHODS[job.method].uses_autoencoder else None
        ),
        method=job.method,
        options=job.environment.options,
        generations=job.generations,
        trained=run.state.last_training >= 0,
    )
