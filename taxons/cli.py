"""The ``taxons`` command line: ``start`` a run from a job file, ``resume`` it, ``status``.

Every error a user can cause (a bad job file, an existing or broken store) is one line on
stderr starting with ``taxons: error:`` and exit code 2; nothing is written before the job,
environment options included, has been validated.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np
from tqdm import tqdm

from taxons import __version__
from taxons.core.job import BACKENDS, METHODS, NAME_PATTERN, Job, JobError, load_job
from taxons.core.methods import METRIC_NAMES
from taxons.envs.environment import ground_truth_axes
from taxons.io.checkpoint import CHECKPOINT_DIR, CheckpointError, checkpoint_problem
from taxons.io.store import Store, StoreError, StoreLock, is_store, stores_under
from taxons.run.pool import EvaluatorPool, PoolError
from taxons.run.ray_pool import RayEvaluatorPool, RayMissingError, require_ray
from taxons.run.session import (
    Run,
    RunComplete,
    RunError,
    check_environment,
    resume_run,
    start_run,
    validate,
)
from taxons.util.provenance import describe as describe_provenance

if TYPE_CHECKING:  # torch comes with them: imported by the commands that run a search
    from taxons.core.search import GenerationReport

__all__ = ["main"]

DEFAULT_STORE_ROOT = Path("store")


def _fail(message: str, code: int = 2) -> None:
    click.echo(f"taxons: error: {message}", err=True)
    sys.exit(code)


def _fail_now(message: str, code: int = 1) -> None:
    """:func:`_fail` without the interpreter's teardown, after a failed write: HDF5 (a broken
    store) and rerun (a stopped file writer) would try their writes again there, HDF5 crashing
    the process (exit 139) and rerun waiting for ever."""
    click.echo(f"taxons: error: {message}", err=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _workers_text(job: Job, workers: int | None) -> str:
    if job.backend == "ray":
        where = job.ray_address or "a Ray instance on this machine"
        return f"Ray actors ({workers or 'one per CPU'}) on {where}"
    return f"{workers or os.cpu_count() or 1} workers"


workers_option = click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Evaluator processes [default: all cores].",
)
backend_option = click.option(
    "--backend",
    type=click.Choice(BACKENDS),
    default=None,
    help="Where evaluations run: this machine's processes, or the actors of a Ray cluster "
    "(pip install 'taxons[ray]') [default: the job's backend, local].",
)
address_option = click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="With --backend ray, the Ray cluster to join: auto, HOST:PORT or ray://HOST:10001 "
    "[default: the job's ray_address; none starts Ray on this machine].",
)
quiet_option = click.option("--quiet", is_flag=True, help="No progress bar.")
viewer_option = click.option(
    "--viewer",
    is_flag=True,
    help="Also stream the recording to a rerun viewer spawned for it.",
)
viewer_address_option = click.option(
    "--viewer-address",
    default=None,
    metavar="URL",
    help="Also stream the recording to the rerun viewer at URL (rerun+http://HOST:PORT/proxy).",
)
#: a week: beyond it a timeout means none, and threading's waits overflow past ~292 years
MAX_WORKER_TIMEOUT = 7 * 24 * 3600.0


def _finite_timeout(ctx, param, value: float) -> float:
    # FloatRange lets nan through (every comparison with it is false) and inf overflows the
    # pool's waits
    if not math.isfinite(value) or not 0 < value <= MAX_WORKER_TIMEOUT:
        raise click.BadParameter(
            f"must be a number of seconds in (0, {MAX_WORKER_TIMEOUT:.0f}], got {value}"
        )
    return value


worker_timeout_option = click.option(
    "--worker-timeout",
    type=float,
    callback=_finite_timeout,
    default=600.0,
    show_default=True,
    help=(
        "Seconds a population's evaluation may take, once the workers are up, before hung "
        "workers are replaced."
    ),
)


@click.group()
@click.version_option(__version__, prog_name="taxons")
def main() -> None:
    """TAXONS: a repertoire of diverse controllers learnt from final camera frames."""
    from taxons.run.campaign import die_with_parent

    die_with_parent()


@main.command(
    epilog=(
        "Examples: taxons start jobs/maze.toml ; "
        "taxons start jobs/maze-smoke.toml --store /tmp/s --seed 3 --workers 2"
    )
)
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    "store_dir",
    type=click.Path(path_type=Path),
    help="Run directory [default: store/<job name>].",
)
@workers_option
@click.option(
    "--seed",
    type=click.IntRange(min=0, max=2**63 - 1),
    default=None,
    help="Override the job's seed.",
)
@click.option(
    "--generations",
    type=click.IntRange(min=1),
    default=None,
    help="Override the job's number of generations.",
)
@click.option(
    "--method",
    type=click.Choice(METHODS),
    default=None,
    help="Override the job's search method.",
)
@click.option("--force", is_flag=True, help="Replace an existing store.")
@backend_option
@address_option
@quiet_option
@worker_timeout_option
@viewer_option
@viewer_address_option
def start(
    job_file: Path,
    store_dir: Path | None,
    workers: int | None,
    seed: int | None,
    generations: int | None,
    method: str | None,
    force: bool,
    backend: str | None,
    address: str | None,
    quiet: bool,
    worker_timeout: float,
    viewer: bool,
    viewer_address: str | None,
) -> None:
    """Start the search described by JOB_FILE."""
    try:
        job = load_job(job_file).with_overrides(
            seed=seed, generations=generations, method=method, backend=backend, ray_address=address
        )
    except JobError as exc:
        _fail(str(exc))
    store_dir = store_dir or DEFAULT_STORE_ROOT / job.name
    try:
        environment = validate(job, str(job_file), workers=workers, address=address)
        run = start_run(job, environment, store_dir, force=force)
    except RunError as exc:
        _fail(exc.message, exc.code)
    _announce(run, workers)
    _execute(run, workers, quiet, worker_timeout, viewer=_viewer(viewer, viewer_address))


def _announce(run: Run, workers: int | None) -> None:
    job = run.job
    if run.started_at:
        click.echo(
            f"taxons {__version__}: resuming {run.path} at generation {run.started_at} "
            f"of {job.generations}, {_workers_text(job, workers)}",
            err=True,
        )
        return
    click.echo(
        f"taxons {__version__}: job {job.name!r} ({job.method} on {job.environment.name}, "
        f"seed {job.seed}, {job.generations} generations) into {run.path}, "
        f"{_workers_text(job, workers)}",
        err=True,
    )
    s = job.search
    # novelty looks among the population's others and the archive: fewer than k at first
    seen = s.population - 1
    if s.novelty_k > seen:
        short = -(-(s.novelty_k - seen) // s.archive_per_generation)
        click.echo(
            f"taxons: note: search.novelty_k = {s.novelty_k} is more than the {seen} other "
            f"policies the first generation has: novelty averages over all there are until "
            f"the archive holds enough (generation {short})",
            err=True,
        )
    if run.environment.spec.bounds is None:
        click.echo(
            f"taxons: note: {job.environment.name} gives no ground-truth position "
            "(no environment.position), so this run reports no coverage",
            err=True,
        )


@main.command(
    epilog="Examples: taxons resume store/maze ; taxons resume store/maze --generations 2000"
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@workers_option
@backend_option
@address_option
@click.option(
    "--generations",
    type=click.IntRange(min=1),
    default=None,
    help="New total budget in generations (extends a finished run).",
)
@quiet_option
@worker_timeout_option
@viewer_option
@viewer_address_option
def resume(
    store_dir: Path,
    workers: int | None,
    backend: str | None,
    address: str | None,
    generations: int | None,
    quiet: bool,
    worker_timeout: float,
    viewer: bool,
    viewer_address: str | None,
) -> None:
    """Continue the run in STORE_DIR from its last checkpoint, exactly."""
    try:
        run = resume_run(
            store_dir,
            generations=generations,
            backend=backend,
            address=address,
            workers=workers,
        )
    except RunComplete as exc:
        click.echo(str(exc))
        return
    except RunError as exc:
        _fail(exc.message, exc.code)
    _announce(run, workers)
    _execute(run, workers, quiet, worker_timeout, viewer=_viewer(viewer, viewer_address))


class _StopRequest:
    """SIGINT and SIGTERM ask the run to stop after the current generation; a second one
    stops it at once (the store is safe to kill)."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._saved: dict = {}

    def __call__(self, signum: int, frame: object) -> None:
        if self.signal is not None:
            os._exit(128 + signum)
        self.signal = signum
        click.echo(
            f"\n{signal.Signals(signum).name}: stopping after this generation "
            "(again to stop at once)",
            err=True,
        )

    def install(self) -> None:
        self._saved = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore(self) -> None:
        for s, handler in self._saved.items():
            signal.signal(s, handler)
        self._saved = {}


def _pool(job: Job, workers: int | None, timeout: float):
    """The evaluator pool of the job's backend."""
    options = {"environment": job.environment.name, "options": job.environment.options}
    if job.backend == "ray":
        pool = RayEvaluatorPool(
            **options, address=job.ray_address or None, workers=workers, timeout=timeout
        )
        click.echo(f"taxons: Ray: {pool.workers} actors", err=True)
        return pool
    return EvaluatorPool(**options, workers=workers, timeout=timeout)


#: without a terminal, a progress line every generations/PROGRESS_LINES generations and at
#: least every PROGRESS_SECONDS
PROGRESS_LINES = 20
PROGRESS_SECONDS = 60.0


def _execute(
    run: Run, workers: int | None, quiet: bool, worker_timeout: float, viewer: str | None
) -> None:
    """Runs ``run`` with a progress bar and a recording, until its budget or a signal."""
    job, stop = run.job, _StopRequest()
    if not quiet:
        # spawning the workers and importing their simulators takes seconds to tens of seconds
        click.echo(
            f"taxons: starting the evaluators ({job.environment.name}, "
            f"{'one per core' if workers is None else workers} process(es)) and the recording",
            err=True,
        )
    from taxons.io.recording import Recorder

    try:
        with run, _pool(job, workers, worker_timeout) as pool:
            # after the pool: ray.init installs signal handlers of its own, which ours
            # replace; restored only once the pool and the store are closed, so that a second
            # Ctrl-C during their shutdown still stops at once with 130, not "Aborted!"
            stop.install()
            recorder = Recorder.for_run(run, viewer=viewer)
            # a bar redrawn with \r where someone watches; where stderr is a file or a pipe
            # (a campaign's child log, `| tail`), one plain line now and then instead
            lines = not quiet and not sys.stderr.isatty()
            bar = tqdm(
                total=job.generations,
                initial=run.started_at,
                disable=quiet or lines,
                unit="gen",
                dynamic_ncols=True,
            )
            started, first = time.perf_counter(), run.state.evaluations
            last_line = [started]
            every = max(1, job.generations // PROGRESS_LINES)

            def show(report: GenerationReport) -> None:
                recorder.log_run(run, report)
                bar.update(1)
                now = time.perf_counter()
                rate = (report.evaluations - first) / (now - started)
                progress = (
                    f"{rate:.0f} eval/s, archive {report.archive_size}, "
                    f"coverage {_percent(report.coverage)}, "
                    f"metric {METRIC_NAMES[report.metric]}"
                )
                bar.set_postfix_str(progress)
                done = report.generation + 1
                due = done % every == 0 or done == job.generations
                if lines and (due or now - last_line[0] >= PROGRESS_SECONDS):
                    last_line[0] = now
                    click.echo(
                        f"generation {done} of {job.generations}: {progress}, "
                        f"{(now - started) / 60:.1f} min this session",
                        err=True,
                    )

            finished = run.execute(
                pool, on_generation=show, should_stop=lambda: stop.signal is not None
            )
            bar.close()
            recorder.close()
            summary = run.store.summary()
    except PoolError as exc:  # raised while the pool starts, before the run steps
        _fail(
            f"{exc}; the store keeps every checkpointed generation: "
            f"'taxons resume {run.path}' continues",
            code=1,
        )
    except RunError as exc:
        # the pool is shut down and the store's lock released by now (the with block)
        (_fail_now if exc.abrupt else _fail)(exc.message, exc.code)
    except OSError as exc:  # the recording's writer
        _fail_now(
            f"writing {run.path} failed: {exc}; the store keeps every checkpointed "
            f"generation: free space or fix the cause, then 'taxons resume {run.path}'"
        )
    except StoreError as exc:
        _fail(str(exc))
    finally:
        stop.restore()
    if not finished:
        click.echo(
            f"stopped after generation {summary['generation']}; continue with: "
            f"taxons resume {run.path}",
            err=True,
        )
        sys.exit(128 + stop.signal)
    click.echo(
        f"done: {summary['generation']} generations, {summary['evaluations']} evaluations, "
        f"archive {summary['archive_size']}, coverage {_percent(summary['coverage'])} "
        f"in {run.path}"
    )


def _viewer(spawn: bool, address: str | None) -> str | None:
    return "spawn" if spawn else address


def _percent(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.2f}%"


@main.command(
    epilog=(
        "Examples: taxons status store/maze --at 500 ; "
        "taxons status store/paper-maze (every store under it)"
    )
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON object.")
@click.option(
    "--at",
    "at",
    type=click.IntRange(min=1),
    multiple=True,
    help="Also give the figures after this many generations (repeatable).",
)
def status(store_dir: Path, as_json: bool, at: tuple[int, ...]) -> None:
    """Print the generation, evaluations, archive size and coverage of a store, or of every
    store under a directory (a campaign's, say) with the progress of them all."""
    if store_dir.is_dir() and not is_store(store_dir):
        stores = stores_under(store_dir)
        if stores:
            _status_of_many(store_dir, stores, as_json)
            return
    try:
        with Store.open(store_dir) as store:
            summary = store.summary()
            detail = store.identity
            history = store.history()
            sessions = store.provenance
            target = store.job.generations
    except (StoreError, JobError) as exc:
        _fail(str(exc))
    damage = _checkpoint_damage(store_dir)
    done = len(history["generation"])
    state = _run_state(store_dir, done, target)
    beyond = [g for g in at if g > done]
    at = tuple(g for g in at if g <= done)
    # where the search's time went, over every session (the history's per-generation parts)
    parts = ("evaluate", "autoencoder", "novelty", "store", "checkpoint")
    timing = {
        "seconds": float(history["wall_time"][-1]) if done else 0.0,
        **{part: float(np.sum(history[f"time_{part}"])) for part in parts},
    }
    points = [
        {
            "generation": g,
            "evaluations": int(history["evaluations"][g - 1]),
            "archive_size": int(history["archive_size"][g - 1]),
            "coverage": float(history["coverage"][g - 1]),
        }
        for g in at
    ]
    if as_json:
        # JSON has no NaN: a run without ground truth reports its coverage as null
        for record in (summary, *points):
            if math.isnan(record["coverage"]):
                record["coverage"] = None
        extra = {"time": timing, "provenance": sessions, **({"at": points} if points else {})}
        progress = {"generations": target, "state": state}
        click.echo(
            json.dumps({**summary, **progress, **detail, **extra, "checkpoint_problem": damage})
        )
        _status_beyond(store_dir, beyond, done)
        if damage:
            sys.exit(1)
        return
    for p in points:
        click.echo(
            f"after {p['generation']} generations: archive {p['archive_size']}, "
            f"coverage {_percent(p['coverage'])}"
        )
    click.echo(
        f"{store_dir}: {detail['method']} on {detail['environment']} (seed {detail['seed']}), "
        f"generation {summary['generation']} of {target} ({state}), "
        f"{summary['evaluations']} evaluations, "
        f"archive {summary['archive_size']}, coverage {_percent(summary['coverage'])}"
    )
    if timing["seconds"] > 0:
        shares = ", ".join(
            f"{part} {100 * timing[part] / timing['seconds']:.1f} %"
            for part in parts
            if timing[part] > 0
        )
        click.echo(f"search time {timing['seconds']:.1f} s: {shares}")
    _echo_provenance(sessions)
    if damage:
        _fail(f"{damage}; 'taxons resume' refuses it", code=1)
    _status_beyond(store_dir, beyond, done)


def _status_beyond(store_dir: Path, beyond: list[int], done: int) -> None:
    # the --at values the store has not reached, each named, after the ones it has
    if beyond:
        for g in beyond[:-1]:
            click.echo(
                f"taxons: error: {store_dir}: --at {g}: the store has {done} generations", err=True
            )
        _fail(f"{store_dir}: --at {beyond[-1]}: the store has {done} generations")


def _run_state(store_dir: Path, generation: int, target: int) -> str:
    """ "done" once the budget is reached, "running" while a process holds the store's lock,
    "stopped" otherwise (resumable with taxons resume)."""
    if generation >= target:
        return "done"
    try:
        StoreLock.check_free(store_dir)
    except StoreError:
        return "running"
    return "stopped"


def _checkpoint_damage(store_dir: Path) -> str | None:
    damage = checkpoint_problem(store_dir / CHECKPOINT_DIR)
    try:
        StoreLock.check_free(store_dir)
    except StoreError:
        # a live run may have replaced its checkpoint between the two reads: look again
        damage = damage and checkpoint_problem(store_dir / CHECKPOINT_DIR)
    return damage


def _echo_provenance(sessions: list[dict]) -> None:
    # what changes a run's bits, once per distinct platform (a resume on another machine
    # or with other packages shows as a second line)
    if not sessions:
        click.echo("ran on: not recorded (a store made before taxons recorded what it ran on)")
        return
    seen: dict[str, list[int]] = {}
    for record in sessions:
        seen.setdefault(describe_provenance(record), []).append(int(record["generation"]))
    for line, starts in seen.items():
        where = ", ".join(str(g) for g in starts)
        click.echo(f"ran on (sessions from generation {where}): {line}")


def _status_of_many(root: Path, stores: list[Path], as_json: bool) -> None:
    rows, done, todo = [], 0, 0
    for path in stores:
        try:
            with Store.open(path) as store:
                summary = store.summary()
                target = store.job.generations
                wall = store.history()["wall_time"]
        except (StoreError, JobError) as exc:
            rows.append({"store": str(path), "error": str(exc)})
            continue
        g = summary["generation"]
        done, todo = done + min(g, target), todo + target
        rows.append(
            {
                "store": str(path),
                "generation": g,
                "generations": target,
                "state": _run_state(path, g, target),
                "coverage": None if math.isnan(summary["coverage"]) else summary["coverage"],
                "seconds": float(wall[-1]) if len(wall) else 0.0,
            }
        )
    if as_json:
        click.echo(json.dumps({"stores": rows, "generations_done": done, "generations": todo}))
        return
    for row in rows:
        if "error" in row:
            click.echo(f"{row['store']}: {row['error']}")
            continue
        cov = "n/a" if row["coverage"] is None else f"{row['coverage']:.2f}%"
        click.echo(
            f"{row['store']}: generation {row['generation']} of {row['generations']} "
            f"({row['state']}), "
            f"coverage {cov}, {row['seconds'] / 60:.1f} min of search"
        )
    finished = sum(1 for r in rows if r.get("generation", -1) >= r.get("generations", 0))
    click.echo(
        f"{root}: {len(rows)} stores, {finished} finished; {done} of {todo} generations "
        f"({100 * done / max(todo, 1):.0f} %)"
    )


@main.command(epilog="Example: taxons verify store/maze --replay 20")
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.option(
    "--replay",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Also run this many archived policies again (drawn at random) and compare.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seeds the --replay draw.")
def verify(store_dir: Path, replay: int, seed: int) -> None:
    """Check a store whole: every chunk's checksum, the lengths and shapes, the values, the
    checkpoint against the archive, and optionally replayed policies. Prints one line per
    problem and exits 1 if there is any; only reads."""
    from taxons.tools.verify import verify_store

    try:
        verdict = verify_store(store_dir, replay=replay, seed=seed)
    except StoreError as exc:
        _fail(str(exc))
    for note in verdict.notes:
        click.echo(f"note: {note}", err=True)
    for problem in verdict.problems:
        click.echo(f"taxons: problem: {problem}", err=True)
    if verdict.problems:
        sys.exit(1)
    replayed = f", {verdict.replayed} policies replayed exactly" if verdict.replayed else ""
    click.echo(
        f"{store_dir}: ok: {verdict.generations} generations, {verdict.policies} archived "
        f"policies, every chunk read{replayed}"
    )


@main.command(
    epilog=(
        "Examples: taxons campaign jobs/campaigns/paper-maze.toml --seeds 5 ; "
        "taxons campaign jobs/campaigns/paper-maze.toml --backend ray --address auto"
    )
)
@click.argument("campaign_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--generations",
    type=click.IntRange(min=1),
    default=None,
    help="Override the campaign's budget (run again without it to extend the same stores).",
)
@click.option(
    "--seeds",
    type=click.IntRange(min=1),
    default=None,
    help="Override the number of seeds (0 to N-1).",
)
@click.option(
    "--backend",
    type=click.Choice(("local", "ray")),
    default=None,
    help="Where runs go: this machine's processes, or one Ray actor per run on a cluster "
    "(pip install 'taxons[ray]') [default: the campaign's backend, local].",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="With --backend ray, the cluster: auto, HOST:PORT or ray://HOST:10001 [default: the "
    "campaign's ray_address; none starts Ray on this machine].",
)
@click.option(
    "--job",
    "only_jobs",
    multiple=True,
    metavar="NAME",
    help="Run only this job's runs (its name, as in the stores' paths); repeat for several.",
)
@click.option(
    "--method",
    "only_methods",
    multiple=True,
    metavar="NAME",
    help="Run only this method's runs; repeat for several.",
)
@click.option(
    "--seed",
    "only_seeds",
    multiple=True,
    type=click.IntRange(min=0),
    metavar="N",
    help="Run only this seed's runs (one of the campaign's seeds); repeat for several.",
)
def campaign(
    campaign_file: Path,
    generations: int | None,
    seeds: int | None,
    backend: str | None,
    address: str | None,
    only_jobs: tuple[str, ...],
    only_methods: tuple[str, ...],
    only_seeds: tuple[int, ...],
) -> None:
    """Run every method x seed x job of CAMPAIGN_FILE, one store each; run it again to resume.

    Finished runs are skipped and unfinished ones resumed from their checkpoints. Ctrl-C or
    SIGTERM stop every run after its generation in flight (exit 130 or 143). On Ray, a run
    whose node is lost resumes from its checkpoint on another node. --job, --method and --seed
    run a part of the campaign, into the same stores: running it again without them does the
    rest.
    """
    from taxons.run.campaign import load_campaign, run_campaign

    try:
        plan = load_campaign(
            campaign_file,
            generations=generations,
            seeds=seeds,
            backend=backend,
            address=address,
            only_jobs=only_jobs,
            only_methods=only_methods,
            only_seeds=only_seeds,
        )
        for job_file in dict.fromkeys(r.job_file for r in plan.runs):
            check_environment(load_job(job_file), str(job_file))
        if plan.backend == "ray":
            require_ray()
    except (JobError, RayMissingError) as exc:
        _fail(str(exc))
    echo = lambda line: click.echo(line, err=True)  # noqa: E731
    # the same command, so that the hint neither starts the rest of a part run unasked nor
    # extends a run made at a smaller --generations to the file's budget
    options = [
        ("--generations", (generations,)),
        ("--seeds", (seeds,)),
        ("--backend", (backend,)),
        ("--address", (address,)),
        ("--job", only_jobs),
        ("--method", only_methods),
        ("--seed", only_seeds),
    ]
    given = [f"{flag} {v}" for flag, values in options for v in values if v is not None]
    again = " ".join([f"taxons campaign {campaign_file}", *given])
    if plan.backend == "ray":
        from taxons.run.ray_campaign import SharedStoreError, run_campaign_on_ray

        try:
            finished, given_up, stopped = run_campaign_on_ray(plan, echo=echo)
        except SharedStoreError as exc:
            _fail(str(exc))
        for run, why in given_up:
            click.echo(f"{run.label}: {why}", err=True)
        failed = [run for run, _ in given_up]
    else:
        finished, failed, stopped = run_campaign(plan, echo=echo)
    if stopped is not None:
        click.echo(f"stopped; continue with: {again}", err=True)
        sys.exit(128 + stopped)
    if failed:
        _fail(
            f"{len(failed)} of {len(plan.runs)} runs failed ({', '.join(r.label for r in failed)});"
            f" their logs are in {plan.store / 'logs'}; '{again}' retries",
            code=1,
        )
    click.echo(f"done: {len(finished)} runs in {plan.store}")


@main.command(epilog="Example: taxons report store/paper-maze --out docs/results/paper-maze")
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory for the figures and tables.",
)
@click.option(
    "--heatmap",
    type=click.Path(path_type=Path),
    default=None,
    help="The store (or run digest) whose coverage grid is drawn [default: the median taxons run].",
)
@click.option(
    "--compare",
    metavar="NAME",
    default=None,
    help="One comparison named NAME of every run, each row its job and method "
    "(job:method): for job files that differ in an option.",
)
def report(paths: tuple[Path, ...], out: Path, heatmap: Path | None, compare: str | None) -> None:
    """Figures, tables and statistics of the stores, campaign directories or campaign files
    in PATHS, or of run digests (the runs/*.run.npz an earlier report wrote, one per run: a
    report made again, or extended by new seeds, without the stores)."""
    from taxons.tools.report import ReportError, find_stores, write_report

    if compare is not None and not re.fullmatch(NAME_PATTERN, compare):
        _fail(
            f"--compare: must be letters, digits, '.', '_' or '-' (it names files), got {compare!r}"
        )
    try:
        stores = find_stores(list(paths))
        if heatmap is not None and heatmap.resolve() not in {s.resolve() for s in stores}:
            raise JobError(f"--heatmap {heatmap}: not one of the stores in this report")
        written = write_report(stores, out, heatmap=heatmap, compare=compare)
    except (JobError, ReportError) as exc:
        _fail(str(exc))
    except (FileNotFoundError, StoreError) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{out}: cannot write the report: {exc.strerror or exc}")
    click.echo(f"report of {len(stores)} runs: {written}")


@main.command(
    epilog="Example: taxons reproduce docs/results/maze-default-1000/runs/maze-ns-seed-0.run.npz"
)
@click.argument("digest", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    "store_dir",
    type=click.Path(path_type=Path),
    help="Run directory [default: store/reproduce/<the digest's name>].",
)
@click.option(
    "--generations",
    type=click.IntRange(min=1),
    default=None,
    help="Run and compare only this many first generations [default: all the digest holds].",
)
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=None,
    help="Torch threads [default: the digest's recorded count, else 1, as campaigns run].",
)
@workers_option
@click.option("--force", is_flag=True, help="Replace an existing store.")
@quiet_option
def reproduce(
    digest: Path,
    store_dir: Path | None,
    generations: int | None,
    threads: int | None,
    workers: int | None,
    force: bool,
    quiet: bool,
) -> None:
    """Run the job of a run DIGEST (a report's runs/*.run.npz) again, with its seed, and
    compare the new run with it bit for bit: exit 0 if identical, 1 if not (naming the first
    generation that differs)."""
    import torch

    from taxons.core.job import parse_job
    from taxons.tools.report import ReportError, load_digest, load_run
    from taxons.tools.reproduce import compare_runs, recorded_threads

    try:
        recorded = load_digest(digest)
        job = parse_job(recorded.job_toml, f"{digest} (job field)")
    except (ReportError, JobError) as exc:
        _fail(str(exc))
    if generations is not None and generations > recorded.generations:
        _fail(f"--generations {generations}: the digest holds {recorded.generations}")
    job = job.with_overrides(generations=generations or recorded.generations)
    threads = threads or recorded_threads(recorded) or 1
    torch.set_num_threads(threads)
    stem = digest.name.removesuffix(".run.npz")
    store_dir = store_dir or DEFAULT_STORE_ROOT / "reproduce" / stem
    try:
        environment = validate(job, str(digest), workers=workers, address=None)
        run = start_run(job, environment, store_dir, force=force)
    except RunError as exc:
        _fail(exc.message, exc.code)
    click.echo(
        f"taxons: reproducing {digest.name} ({job.method} on {job.environment.name}, seed "
        f"{job.seed}, {job.generations} generations, {threads} torch thread(s)) into {store_dir}",
        err=True,
    )
    _execute(run, workers, quiet, 600.0, viewer=None)
    result = compare_runs(load_run(store_dir), recorded)
    click.echo(f"{digest.name}: {result.describe()}")
    if not result.identical:
        sys.exit(1)


def _repertoire(store_dir: Path):
    from taxons.tools.repertoire import Repertoire

    try:
        return Repertoire(store_dir)
    except StoreError as exc:
        _fail(str(exc))


def _parse_range(text: str) -> tuple[int, int]:
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            return int(lo), int(lo) + 1
        return int(lo or 0), int(hi) if hi else 2**31
    except ValueError:
        raise click.BadParameter(f"expected G, A:B, A: or :B, got {text!r}") from None


@main.command(epilog="Example: taxons export store/maze --to out/ --generations 900:1000")
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.option(
    "--to",
    "out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Directory to write into.",
)
@click.option(
    "--generations",
    default=None,
    metavar="A:B",
    help="Only policies archived in generations A (included) to B (excluded).",
)
@click.option("--indices", default=None, metavar="I,J,...", help="Only these archive indices.")
@click.option("--force", is_flag=True, help="Replace an earlier export in the directory.")
def export(
    store_dir: Path, out: Path, generations: str | None, indices: str | None, force: bool
) -> None:
    """Write the archive of STORE_DIR as CSV, .npy, PNG frames, a contact sheet and a coverage
    heatmap, with a README saying what each file is."""
    from taxons.tools.repertoire import clear_export

    rep = _repertoire(store_dir)
    try:
        span = _parse_range(generations) if generations else None
        chosen = [int(i) for i in indices.split(",")] if indices else None
    except (click.BadParameter, ValueError) as exc:
        _fail(f"--generations/--indices: {exc}")
    done = int(rep.archive["generation"].max()) + 1 if len(rep) else 0
    if span is not None and span[0] >= span[1]:
        _fail(f"--generations {generations}: an empty range (A:B takes A <= g < B)")
    if span is not None and span[0] >= done:
        _fail(f"--generations {generations}: the store has generations 0-{done - 1} only")
    try:
        clear_export(out, replace=force)
    except FileExistsError as exc:
        _fail(str(exc))
    try:
        written = rep.export(out, generations=span, indices=chosen)
    except IndexError as exc:
        _fail(str(exc.args[0]))
    except OSError as exc:
        _fail(f"{out}: cannot write the export: {exc.strerror or exc}")
    n = written["policies"]
    click.echo(f"exported {n} {'policy' if n == 1 else 'policies'} to {out} (see {out / 'README'})")


def _window_size(ctx, param, value: str) -> tuple[int, int]:
    match = re.fullmatch(r"([1-9][0-9]{2,4})x([1-9][0-9]{2,4})", value)
    if match is None:
        raise click.BadParameter(f"expected WIDTHxHEIGHT in points, e.g. 2400x1300, got {value!r}")
    return int(match[1]), int(match[2])


@main.command(
    epilog=(
        "Examples: taxons view store/maze ; taxons view store/maze --at 100 ; "
        "taxons view store/maze --screenshot maze.png"
    )
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.option(
    "--at",
    type=click.IntRange(min=1),
    default=None,
    help="Open after this many generations [default: all the store has].",
)
@click.option(
    "--screenshot",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the viewer's window to this PNG (a headless viewer), then quit.",
)
@click.option(
    "--window-size",
    "window",
    default="2400x1300",
    callback=_window_size,
    help="The viewer window's size in points [default: 2400x1300].",
)
def view(store_dir: Path, at: int | None, screenshot: Path | None, window) -> None:
    """Open a run's recordings in the rerun viewer at its last generation (or --at), paused,
    with this version's layout; a recording opened with plain `rerun` starts at generation 0
    and plays."""
    from taxons.io.recording import ViewerError, recordings_of, show

    if screenshot is not None and not screenshot.parent.is_dir():
        _fail(f"{screenshot}: no such directory {screenshot.parent}")
    try:
        with Store.open(store_dir) as store:
            environment = store.identity["environment"]
            bounds = store.bounds
            run_id = store.run_id
            done = len(store.history()["generation"])
    except StoreError as exc:
        _fail(str(exc))
    if not recordings_of(store_dir):
        _fail(f"{store_dir}: no recording (run*.rrd) to show")
    if done == 0:
        _fail(f"{store_dir}: no generation recorded yet")
    if at is not None and at > done:
        _fail(f"{store_dir}: --at {at}: the store has {done} generations")
    generations = at or done
    try:
        address = show(
            store_dir,
            environment=environment,
            bounds=bounds,
            run_id=run_id,
            generation=generations - 1,
            screenshot=screenshot,
            window=window,
        )
    except ViewerError as exc:
        _fail_now(str(exc))
    if screenshot is not None:
        click.echo(f"{screenshot}: {store_dir} after {generations} generations")
    else:
        click.echo(
            f"{store_dir}: open in the rerun viewer at {address}, after {generations} "
            "generations, paused (press play, or drag the time cursor at the bottom)"
        )


@main.command(
    # so that "replay S -1" reaches the index check rather than click's "no such option"
    context_settings={"ignore_unknown_options": True},
    epilog="Example: taxons replay store/maze 17 (writes store/maze/replays/replay-17.rrd)",
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.argument("index", type=int)
@click.option(
    "--recording",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="rerun recording to write [default: STORE_DIR/replays/replay-INDEX.rrd].",
)
@click.option("--force", is_flag=True, help="Overwrite an existing recording file.")
def replay(store_dir: Path, index: int, recording: Path | None, force: bool) -> None:
    """Re-run archived policy INDEX, print its final position, and log its trajectory and
    final frame to a rerun recording (kept out of the run's own run*.rrd)."""
    path = recording or store_dir / "replays" / f"replay-{index}.rrd"
    if path.exists() and not force:
        _fail(f"{path}: exists; use --force to overwrite it, or --recording another file")
    if recording is not None and not recording.parent.is_dir():
        _fail(f"{recording}: no such directory {recording.parent}")
    rep = _repertoire(store_dir)
    try:
        position, frame, trajectory = rep.replay(index)
    except IndexError as exc:
        _fail(str(exc.args[0]))
    stored = rep.archive["positions"][index]
    same = np.array_equal(frame, rep.archive["frames"][index]) and np.array_equal(
        position, stored, equal_nan=True
    )
    from taxons.io.recording import write_replay

    path.parent.mkdir(exist_ok=True)
    try:
        write_replay(
            path,
            environment=rep.job.environment.name,
            bounds=rep.bounds,
            frame=frame,
            stored_frame=rep.archive["frames"][index],
            trajectory=trajectory,
            options=rep.job.environment.options,
        )
    except OSError as exc:
        _fail_now(str(exc))
    units, _ = ground_truth_axes(rep.job.environment.name)
    click.echo(
        f"policy {index}: final position ({position[0]:.4g}, {position[1]:.4g}) {units}; "
        f"{'the same frame and position as stored' if same else 'DIFFERS from the stored outcome'}"
        f"; recording {path} (open it with: rerun {path})"
    )
    if not same:
        sys.exit(1)


@main.command(
    epilog=(
        "Examples: taxons reach store/maze --goal-position 100 500 ; "
        "taxons reach store/maze --evaluate"
    )
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@click.option(
    "--goal",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    default=None,
    help="Goal observation image (resized to 64x64).",
)
@click.option(
    "--goal-position",
    type=float,
    nargs=2,
    default=None,
    metavar="X Y",
    help="Render the goal observation for this position first.",
)
@click.option(
    "--evaluate",
    "grid_eval",
    is_flag=True,
    help="Reach a grid of goal positions over the bounds and report the errors.",
)
@click.option(
    "--cells",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Goals per side of the --evaluate grid.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where frames and figures go [default: STORE_DIR/reach].",
)
def reach(
    store_dir: Path, goal: Path | None, goal_position, grid_eval: bool, cells: int, out: Path | None
) -> None:
    """Goal reaching (the paper's Section VI): pick the archived policy whose outcome
    descriptor is nearest the goal observation's, and replay it."""
    from taxons.io.figures import save_png
    from taxons.tools.repertoire import load_goal_image

    if sum(x is not None and x is not False for x in (goal, goal_position, grid_eval)) != 1:
        _fail("give exactly one of --goal IMAGE, --goal-position X Y, --evaluate")
    rep = _repertoire(store_dir)
    out = out or store_dir / "reach"
    units, _ = ground_truth_axes(rep.job.environment.name)
    try:
        # the last checkpoint's network, read (and checked) before anything is made
        rep.autoencoder  # noqa: B018
        if grid_eval:
            result = rep.evaluate_reaching(cells)
            errors = result["errors"]
            from taxons.io.figures import heatmap_figure

            out.mkdir(parents=True, exist_ok=True)
            heatmap_figure(
                positions=result["goals"],
                bounds=rep.bounds,
                grid=cells,
                environment=rep.job.environment.name,
                values=errors,
                title=f"{rep.job.name}: goal-reaching error, {len(errors)} goals",
                label=f"distance goal - reached ({units})",
                path=out / "reach-error.png",
            )
            dropped = cells * cells - len(errors)
            left = f", {dropped} inside obstacles left out" if dropped else ""
            click.echo(
                f"{len(errors)} goals of a {cells}x{cells} grid{left}: distance from goal to "
                f"reached, mean {errors.mean():.4g}, median {np.median(errors):.4g} {units} "
                f"(bounds {rep.bounds.tolist()}); heatmap {out / 'reach-error.png'}"
            )
            return
        notes: list[str] = []
        if goal is not None:
            frame = load_goal_image(goal, notes)
        else:
            frame = rep.goal_frame(goal_position)
        for note in notes:
            click.echo(f"taxons: note: {note}", err=True)
        result = rep.reach(frame, goal_position)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError, CheckpointError) as exc:
        _fail(str(exc))
    # a goal's files are named by the policy it picked, so goals reached one after another
    # keep each pair (goal and outcome) side by side
    saved = out / f"reached-{result.index}.png"
    goal_saved = out / f"goal-{result.index}.png"
    save_png(saved, result.frame)
    save_png(goal_saved, frame)
    x, y = result.reached
    missed = ""
    if result.goal is not None:
        missed = (
            f", {float(np.linalg.norm(result.reached - result.goal)):.4g} {units} from the goal"
        )
    click.echo(
        f"policy {result.index}: reached ({x:.4g}, {y:.4g}) {units}{missed}; final frame "
        f"{saved}, goal {goal_saved}"
    )


if __name__ == "__main__":
    main()
