"""The commands that run searches: ``start``, ``resume``, ``campaign``, ``reproduce``."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import click
import numpy as np
from tqdm import tqdm

from taxons import __version__
from taxons.cli.common import (
    DEFAULT_STORE_ROOT,
    backend_options,
    duration,
    fail,
    fail_now,
    percent,
    quiet_option,
    store_path,
    viewer_address_option,
    viewer_option,
    viewer_target,
    worker_timeout_option,
    workers_option,
    workers_text,
)
from taxons.core.config import MAX_THREADS
from taxons.core.job import JobError, load_job
from taxons.core.methods import METHODS, METRIC_NAMES, training_due
from taxons.core.records import GenerationReport
from taxons.run.control import ProgressLines, StopRequest
from taxons.run.ray_pool import RayMissingError
from taxons.run.session import (
    WORKER_TIMEOUT,
    Run,
    RunComplete,
    open_run,
    resume_run,
    run_session,
)
from taxons.run.validation import RunError


@click.command(
    epilog=(
        "Examples: taxons start jobs/maze.toml ; "
        "taxons start jobs/maze-smoke.toml --store /tmp/s --seed 3 --workers 2"
    )
)
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    "store_dir",
    type=click.Path(),
    callback=store_path,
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
    type=click.Choice(tuple(METHODS)),
    default=None,
    help="Override the job's search method.",
)
@click.option("--force", is_flag=True, help="Replace an existing store.")
@backend_options(what="evaluations", default_from="job")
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
        fail(str(exc))
    store_dir = store_dir or DEFAULT_STORE_ROOT / job.name
    try:
        run = open_run(
            job, store_dir, source=str(job_file), workers=workers, address=address, force=force
        )
    except RunError as exc:
        fail(exc.message, exc.code)
    _announce(run, workers)
    _execute(run, workers, quiet, worker_timeout, viewer=viewer_target(viewer, viewer_address))


def _announce(run: Run, workers: int | None) -> None:
    job = run.job
    if run.started_at:
        click.echo(
            f"taxons {__version__}: resuming {run.path} at generation {run.started_at} "
            f"of {job.generations}, {workers_text(job, workers)}",
            err=True,
        )
        return
    click.echo(
        f"taxons {__version__}: job {job.name!r} ({job.method} on {job.environment.name}, "
        f"seed {job.seed}, {job.generations} generations) into {run.path}, "
        f"{workers_text(job, workers)}",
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


@click.command(
    epilog="Examples: taxons resume store/maze ; taxons resume store/maze --generations 2000"
)
@click.argument("store_dir", type=click.Path(path_type=Path))
@workers_option
@backend_options(what="evaluations", default_from="job")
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
        fail(exc.message, exc.code)
    _announce(run, workers)
    _execute(run, workers, quiet, worker_timeout, viewer=viewer_target(viewer, viewer_address))


def _terminal_width() -> int:
    """stderr's width as its terminal reports it (0 where it reports none)."""
    try:
        return os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError):
        return 0


def _processes(workers: int | None) -> str:
    if workers is None:
        return "one process a core"
    return f"{workers} process" + ("" if workers == 1 else "es")


def _execute(
    run: Run, workers: int | None, quiet: bool, worker_timeout: float, viewer: str | None
) -> None:
    """Runs ``run`` with a progress bar and a recording, until its budget or a signal."""
    job, stop = run.job, StopRequest()
    if not quiet:
        # spawning the workers and importing their simulators takes seconds to tens of seconds
        click.echo(
            f"taxons: starting the evaluators ({job.environment.name}, "
            f"{_processes(workers)}) and the recording",
            err=True,
        )
    progress = _Progress(run, quiet=quiet)
    stop.note = progress.stopping_note

    def on_start(pool) -> None:
        if job.backend == "ray":
            click.echo(f"taxons: Ray: {pool.workers} actors", err=True)
        # after the pool: ray.init installs signal handlers of its own, which ours replace;
        # restored only once the pool and the store are closed, so that a second Ctrl-C
        # during their shutdown still stops at once with 130, not "Aborted!"
        stop.install()
        progress.start()

    try:
        end = run_session(
            run,
            workers=workers,
            worker_timeout=worker_timeout,
            viewer=viewer,
            on_start=on_start,
            on_generation=progress.show,
            should_stop=stop,
        )
    except RunError as exc:
        # the pool is shut down and the store's lock released by now
        (fail_now if exc.abrupt else fail)(exc.message, exc.code)
    finally:
        progress.close()
        stop.restore()
    summary = end.summary
    if not end.finished:
        click.echo(
            f"stopped after generation {summary['generation']}; continue with: "
            f"taxons resume {run.path}",
            err=True,
        )
        sys.exit(128 + stop.signal)
    click.echo(
        f"done: {summary['generation']} generations, {summary['evaluations']} evaluations, "
        f"archive {summary['archive_size']}, coverage {percent(summary['coverage'])} "
        f"in {run.path}"
    )


class _Progress:
    """A session's progress: a bar redrawn with \\r where someone watches; where stderr is a
    file or a pipe (a log, ``| tail``), one plain line now and then instead
    (:class:`ProgressLines`); and the time to go, from the run's history as ``taxons status``
    reads it (:func:`taxons.tools.status.time_to_go`), carried on here so that it counts the
    trainings left apart from the generations."""

    def __init__(self, run: Run, *, quiet: bool):
        self.run, self.job, self.quiet = run, run.job, quiet
        self.lines = not quiet and not sys.stderr.isatty()
        self.bar = tqdm(disable=True)
        self.progress_lines = None  # from the first generation on, as the bar
        self.started = self.last = 0.0
        self.first = run.state.evaluations
        self.walls: list[float] = []
        self.trained: list[bool] = []
        self.trains = METHODS[self.job.method].trains
        self.interval = self.job.autoencoder.train_interval
        self.to_go = None

    def stopping_note(self) -> str:
        """What a stop waits for beyond the generation in flight: its training, which can
        take a minute (the generation in flight is the one after those timed)."""
        if training_due(len(self.walls), interval=self.interval, trains=self.trains):
            to_go = self.to_go
            known = to_go and to_go.training_seconds is not None
            return " and its training" + (
                f" (about {duration(to_go.generation_seconds + to_go.training_seconds)})"
                if known
                else ""
            )
        return ""

    def start(self) -> None:
        """Once the pool is up: the history so far, and the bar."""
        job = self.job
        history = self.run.store.history()
        self.walls[:] = history["wall_time"].tolist()
        self.trained[:] = np.isfinite(history["ae_loss"]).tolist()
        self.bar = tqdm(
            total=job.generations,
            initial=self.run.started_at,
            disable=self.quiet or self.lines,
            unit="gen",
            # a terminal that reports no size (0x0: some containers' and serial consoles')
            # got no bar at all from tqdm (its width and height read 0): it gets 80 x 24
            **({"dynamic_ncols": True} if _terminal_width() else {"ncols": 80, "nrows": 24}),
            # tqdm's own time left is one pace over generations and trainings alike, which
            # jumped at every training: the postfix gives time_to_go's instead
            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
        )
        self.started = self.last = time.perf_counter()
        self.progress_lines = ProgressLines(job.generations)

    def show(self, report: GenerationReport) -> None:
        """One generation done: the bar, its postfix, and a line where one is due."""
        from taxons.tools.status import time_to_go

        job = self.job
        self.bar.update(1)
        now = time.perf_counter()
        self.walls.append((self.walls[-1] if self.walls else 0.0) + now - self.last)
        self.last = now
        self.trained.append(bool(np.isfinite(report.ae_loss)))
        self.to_go = time_to_go(
            np.array(self.walls),
            np.array(self.trained),
            target=job.generations,
            interval=self.interval,
            trains=self.trains,
            session_start=self.run.started_at,
        )
        rate = (report.evaluations - self.first) / (now - self.started)
        progress = (
            f"{rate:.0f} eval/s, archive {report.archive_size}, "
            f"coverage {percent(report.coverage)}, metric {METRIC_NAMES[report.metric]}"
        )
        if self.to_go and self.to_go.seconds:
            progress += f", about {duration(self.to_go.seconds)} to go"
        self.bar.set_postfix_str(progress)
        done = report.generation + 1
        if report.ae_undone:
            self.bar.write(
                f"generation {done}: the training ended above "
                f"{job.autoencoder.divergence_guard:g}x its frames' loss before it and was "
                "undone (autoencoder.divergence_guard): the network is the one before it",
                file=sys.stderr,
            )
        if self.lines and self.progress_lines.due(done):
            click.echo(
                f"generation {done} of {job.generations}: {progress}, "
                f"{(now - self.started) / 60:.1f} min this session",
                err=True,
            )

    def close(self) -> None:
        self.bar.close()


@click.command(
    epilog=(
        "Examples: taxons campaign jobs/campaigns/paper-maze.toml --seeds 5 ; "
        "taxons campaign jobs/campaigns/paper-maze.toml --backend ray --address auto ; "
        "taxons campaign jobs/campaigns/ant-500.toml --kept docs/results/ant-500/runs"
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
    "--parallel",
    type=click.IntRange(min=1),
    default=None,
    help="Run at most this many at once [default: the file's parallel] (the same stores).",
)
@click.option(
    "--workers-per-run",
    type=click.IntRange(min=1),
    default=None,
    help="Evaluator processes of each run [default: the file's workers_per_run] (the same "
    "stores where the file pins threads_per_run, as the shipped campaigns do).",
)
@backend_options(what="runs", default_from="campaign")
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
@click.option(
    "--kept",
    multiple=True,
    type=click.Path(path_type=Path),
    metavar="DIGESTS",
    help="Count the runs kept as run digests here (a digest, or a directory of them such as "
    "a report's runs/) as finished, where a digest ran the campaign's job for the whole "
    "budget: on a machine without the stores, only what the results lack runs. Repeat for "
    "several.",
)
def campaign(
    campaign_file: Path,
    generations: int | None,
    seeds: int | None,
    parallel: int | None,
    workers_per_run: int | None,
    backend: str | None,
    address: str | None,
    only_jobs: tuple[str, ...],
    only_methods: tuple[str, ...],
    only_seeds: tuple[int, ...],
    kept: tuple[Path, ...],
) -> None:
    """Run every method x seed x job of CAMPAIGN_FILE, one store each; run it again to resume.

    Finished runs are skipped and unfinished ones resumed from their checkpoints. Ctrl-C or
    SIGTERM stop every run after its generation in flight (exit 130 or 143). On Ray, a run
    whose node is lost resumes from its checkpoint on another node. --job, --method and --seed
    run a part of the campaign, into the same stores: running it again without them does the
    rest. --kept counts the runs whose digests a results directory keeps as done.
    """
    from taxons.io.digest import DigestError, load_digests
    from taxons.run.campaign import check_campaign, load_campaign
    from taxons.run.scheduler import run_campaign

    try:
        digests = load_digests(list(kept)) if kept else []
        plan = load_campaign(
            campaign_file,
            generations=generations,
            seeds=seeds,
            backend=backend,
            address=address,
            parallel=parallel,
            workers_per_run=workers_per_run,
            only_jobs=only_jobs,
            only_methods=only_methods,
            only_seeds=only_seeds,
            kept=digests,
        )
        check_campaign(plan)
    except (JobError, RayMissingError, DigestError) as exc:
        fail(str(exc))
    echo = lambda line: click.echo(line, err=True)  # noqa: E731
    # the same command, so that the hint neither starts the rest of a part run unasked nor
    # extends a run made at a smaller --generations to the file's budget
    options = [
        ("--generations", (generations,)),
        ("--seeds", (seeds,)),
        ("--parallel", (parallel,)),
        ("--workers-per-run", (workers_per_run,)),
        ("--backend", (backend,)),
        ("--address", (address,)),
        ("--job", only_jobs),
        ("--method", only_methods),
        ("--seed", only_seeds),
        ("--kept", kept),
    ]
    given = [f"{flag} {v}" for flag, values in options for v in values if v is not None]
    again = " ".join([f"taxons campaign {campaign_file}", *given])
    if plan.backend == "ray":
        from taxons.run.ray_campaign import SharedStoreError, run_campaign_on_ray

        try:
            result = run_campaign_on_ray(plan, echo=echo)
        except SharedStoreError as exc:
            fail(str(exc))
    else:
        result = run_campaign(plan, echo=echo)
    for run, why in result.failed:
        click.echo(f"{run.label}: {why}", err=True)
    finished, failed, stopped = result.finished, [run for run, _ in result.failed], result.stopped
    if stopped is not None:
        click.echo(f"stopped; continue with: {again}", err=True)
        sys.exit(128 + stopped)
    if failed:
        fail(
            f"{len(failed)} of {len(plan.runs)} runs failed ({', '.join(r.label for r in failed)});"
            f" their logs are in {plan.store / 'logs'}; '{again}' retries",
            code=1,
        )
    click.echo(f"done: {len(finished)} runs in {plan.store}")


@click.command(
    epilog="Example: taxons reproduce docs/results/maze-default-1000/runs/maze-ns-seed-0.run.npz"
)
@click.argument("digest", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    "store_dir",
    type=click.Path(),
    callback=store_path,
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
    type=click.IntRange(min=1, max=MAX_THREADS),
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

    from taxons.io.digest import DigestError, load_run
    from taxons.tools.reproduce import compare_runs, platform_difference, reproduction

    try:
        plan = reproduction(digest, generations=generations, threads=threads)
    except (DigestError, JobError, ValueError) as exc:
        fail(str(exc))
    job, threads, recorded = plan.job, plan.threads, plan.digest
    torch.set_num_threads(threads)
    stem = digest.name.removesuffix(".run.npz")
    store_dir = store_dir or DEFAULT_STORE_ROOT / "reproduce" / stem
    try:
        run = open_run(
            job, store_dir, source=str(digest), workers=workers, force=force, stored=True
        )
    except RunError as exc:
        fail(exc.message, exc.code)
    click.echo(
        f"taxons: reproducing {digest.name} ({job.method} on {job.environment.name}, seed "
        f"{job.seed}, {job.generations} generations, {threads} torch thread(s)) into {store_dir}",
        err=True,
    )
    _execute(run, workers, quiet, WORKER_TIMEOUT, viewer=None)
    again = load_run(store_dir)
    result = compare_runs(again, recorded)
    click.echo(f"{digest.name}: {result.describe()}")
    if not result.identical:
        click.echo(f"taxons: note: {platform_difference(again, recorded)}", err=True)
        sys.exit(1)
