"""The ``taxons`` command line: ``start`` a run from a job file, ``status`` of a store.

Every error a user can cause (a bad job file, an existing or broken store) is one line on
stderr starting with ``taxons: error:`` and exit code 2; nothing is written before the job,
environment options included, has been validated.
"""

from __future__ import annotations

import inspect
import json
import os
import sys
import time
from pathlib import Path

import click
from tqdm import tqdm

from taxons import __version__
from taxons.environment import (
    EnvironmentSpec,
    UnknownEnvironmentError,
    make_environment,
    resolve_environment,
)
from taxons.job import Job, JobError, load_job
from taxons.pool import EvaluatorPool
from taxons.search import METRIC_NAMES, GenerationReport, Search
from taxons.store import Store, StoreError

__all__ = ["main"]

DEFAULT_STORE_ROOT = Path("store")


def _fail(message: str, code: int = 2) -> None:
    click.echo(f"taxons: error: {message}", err=True)
    sys.exit(code)


def check_environment(job: Job, source: str):
    """Builds the job's environment in this process to validate its options.

    Raises:
        JobError: the environment is unknown or rejects its options.
    """
    env = job.environment
    try:
        cls = resolve_environment(env.name)
    except UnknownEnvironmentError as exc:
        raise JobError(f"{source}: environment.name: {exc}") from None
    known = [
        p.name
        for p in inspect.signature(cls).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    ]
    unknown = sorted(set(env.options) - set(known))
    if unknown:
        raise JobError(
            f"{source}: environment.{unknown[0]}: unknown option for {env.name!r} "
            f"(known: {', '.join(known)})"
        )
    try:
        return make_environment(env.name, env.options)
    except (TypeError, ValueError) as exc:
        raise JobError(f"{source}: {exc}") from None


@click.group()
@click.version_option(__version__, prog_name="taxons")
def main() -> None:
    """TAXONS: a repertoire of diverse controllers learnt from final camera frames."""


@main.command()
@click.argument("job_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    "store_dir",
    type=click.Path(path_type=Path),
    help="Run directory [default: store/<job name>].",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Evaluator processes [default: all cores].",
)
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
@click.option("--force", is_flag=True, help="Replace an existing store.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def start(
    job_file: Path,
    store_dir: Path | None,
    workers: int | None,
    seed: int | None,
    generations: int | None,
    force: bool,
    quiet: bool,
) -> None:
    """Start the search described by JOB_FILE."""
    try:
        job = load_job(job_file).with_overrides(seed=seed, generations=generations)
        environment = check_environment(job, str(job_file))
    except JobError as exc:
        _fail(str(exc))
    store_dir = store_dir or DEFAULT_STORE_ROOT / job.name
    try:
        store = Store.create(store_dir, job=job, spec=environment.spec, force=force)
    except StoreError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"{store_dir}: cannot create the store: {exc.strerror or exc}")
    workers = workers or os.cpu_count() or 1
    click.echo(
        f"taxons {__version__}: job {job.name!r} ({job.method} on {job.environment.name}, "
        f"seed {job.seed}, {job.generations} generations) into {store_dir}, "
        f"{workers} workers",
        err=True,
    )
    _run(job, environment.spec, environment.initial_params, store, workers, quiet)


def _run(
    job: Job, spec: EnvironmentSpec, initial_params, store: Store, workers: int, quiet: bool
) -> None:
    with (
        store,
        EvaluatorPool(
            environment=job.environment.name, options=job.environment.options, workers=workers
        ) as pool,
    ):
        search = Search(
            job=job, spec=spec, evaluate=pool.evaluate, store=store, initial_params=initial_params
        )
        bar = tqdm(total=job.generations, disable=quiet, unit="gen", dynamic_ncols=True)
        started = time.perf_counter()

        def show(report: GenerationReport) -> None:
            bar.update(1)
            rate = report.evaluations / (time.perf_counter() - started)
            bar.set_postfix_str(
                f"{rate:.0f} eval/s, archive {report.archive_size}, "
                f"coverage {report.coverage:.2f}%, {METRIC_NAMES[report.metric]}"
            )

        try:
            search.run(job.generations, on_generation=show)
        except KeyboardInterrupt:
            bar.close()
            click.echo(
                f"\ninterrupted: {store.generations_done} generations are in {store.path}", err=True
            )
            sys.exit(130)
        bar.close()
        summary = store.summary()
    click.echo(
        f"done: {summary['generation']} generations, {summary['evaluations']} evaluations, "
        f"archive {summary['archive_size']}, coverage {summary['coverage']:.2f}% "
        f"in {store.path}"
    )


@main.command()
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
    """Print the generation, evaluations, archive size and coverage of a store."""
    try:
        with Store.open(store_dir) as store:
            summary = store.summary()
            attrs = store.file.attrs
            detail = {k: str(attrs[k]) for k in ("environment", "method", "seed", "version")}
            history = store.history()
    except StoreError as exc:
        _fail(str(exc))
    done = len(history["generation"])
    later = [g for g in at if g > done]
    if later:
        _fail(f"{store_dir}: --at {later[0]}: the store has {done} generations")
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
        click.echo(json.dumps({**summary, **detail, **({"at": points} if at else {})}))
        return
    for p in points:
        click.echo(
            f"after {p['generation']} generations: archive {p['archive_size']}, "
            f"coverage {p['coverage']:.2f}%"
        )
    click.echo(
        f"{store_dir}: {detail['method']} on {detail['environment']} (seed {detail['seed']}), "
        f"generation {summary['generation']}, {summary['evaluations']} evaluations, "
        f"archive {summary['archive_size']}, coverage {summary['coverage']:.2f}%"
    )


if __name__ == "__main__":
    main()
