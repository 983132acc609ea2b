"""What every ``taxons`` command shares: the one-line errors and their exit codes, and the
options several commands take.

Every error a user can cause (a bad job file, an existing or broken store) is one line on
stderr starting with ``taxons: error:`` and exit code 2; nothing is written before the job,
environment options included, has been validated.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import click

from taxons.core.job import BACKENDS, Job
from taxons.run.session import WORKER_TIMEOUT

DEFAULT_STORE_ROOT = Path("store")


def fail(message: str, code: int = 2) -> None:
    click.echo(f"taxons: error: {message}", err=True)
    sys.exit(code)


def fail_now(message: str, code: int = 1) -> None:
    """:func:`fail` without the interpreter's teardown, after a failed write: HDF5 (a broken
    store) and rerun (a stopped file writer) would try their writes again there, HDF5 crashing
    the process (exit 139) and rerun waiting for ever."""
    click.echo(f"taxons: error: {message}", err=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def workers_text(job: Job, workers: int | None) -> str:
    if job.backend == "ray":
        where = job.ray_address or "a Ray instance on this machine"
        # Ray retries an address it cannot reach for a minute or more before it says so
        wait = "; connecting (Ray tries an unreachable address for a minute or more)"
        return f"Ray actors ({workers or 'one per CPU'}) on {where}" + (
            wait if job.ray_address else ""
        )
    return f"{workers or os.cpu_count() or 1} workers"


workers_option = click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Evaluator processes [default: all cores].",
)


def backend_options(*, what: str, default_from: str):
    """``--backend`` and ``--address``, one pair for every command that can run on Ray:
    ``what`` says what goes to the cluster ("evaluations", "runs") and ``default_from`` whose
    settings stand when they are not given ("job", "campaign")."""
    places = {
        "evaluations": "Where evaluations run: this machine's processes, or the actors of a "
        "Ray cluster",
        "runs": "Where runs go: this machine's processes, or one Ray actor per run on a cluster",
    }[what]
    backend = click.option(
        "--backend",
        type=click.Choice(BACKENDS),
        default=None,
        help=f"{places} (pip install 'taxons[ray]') [default: the "
        f"{default_from}'s backend, local].",
    )
    address = click.option(
        "--address",
        default=None,
        metavar="ADDR",
        help="With --backend ray, the Ray cluster to join: auto, HOST:PORT or "
        f"ray://HOST:10001 [default: the {default_from}'s ray_address; none starts Ray on "
        "this machine].",
    )
    return lambda command: backend(address(command))


quiet_option = click.option("--quiet", is_flag=True, help="No progress bar.")
viewer_option = click.option(
    "--viewer",
    is_flag=True,
    help="Also stream the recording to a rerun viewer spawned for it.",
)


def _viewer_url(ctx, param, value: str | None) -> str | None:
    """Refuses, before anything starts, an address rerun cannot connect to (it had failed with
    a traceback once the run was under way, leaving a store behind)."""
    if value is None:
        return None
    from urllib.parse import urlsplit

    try:
        url = urlsplit(value)
        port = url.port
    except ValueError as exc:
        raise click.BadParameter(f"{value!r}: {exc}") from None
    if url.scheme not in ("rerun", "rerun+http", "rerun+https") or not url.hostname or not port:
        raise click.BadParameter(
            f"{value!r}: expected rerun+http://HOST:PORT/proxy (what 'rerun' prints)"
        )
    return value


viewer_address_option = click.option(
    "--viewer-address",
    default=None,
    metavar="URL",
    callback=_viewer_url,
    help="Also stream the recording to the rerun viewer at URL (rerun+http://HOST:PORT/proxy).",
)
#: a week: beyond it a timeout means none, and threading's waits overflow past ~292 years
MAX_WORKER_TIMEOUT = 7 * 24 * 3600.0


def store_path(ctx, param, value: str | None) -> Path | None:
    """``--store``'s value as a path; an empty one is refused (it had made the current
    directory the store)."""
    if value is None:
        return None
    if not value.strip():
        raise click.BadParameter("an empty path (name the run's directory)")
    return Path(value)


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
    default=WORKER_TIMEOUT,
    show_default=True,
    help=(
        "Seconds a population's evaluation may take, once the workers are up, before hung "
        "workers are replaced."
    ),
)


def viewer_target(spawn: bool, address: str | None) -> str | None:
    return "spawn" if spawn else address


def percent(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.2f}%"


def to_go_line(to_go) -> str:
    """``status``'s line on a :class:`~taxons.tools.status.ToGo`."""
    left = f"{to_go.generations} generations"
    pace = f"{to_go.generation_seconds:.1f} s a generation"
    if to_go.trainings:
        left += f" and {to_go.trainings} training{'s' if to_go.trainings > 1 else ''}"
        if to_go.training_seconds is not None:
            pace += f", the next training about {duration(to_go.training_seconds)} more"
    if to_go.seconds is None:
        return f"to go: {left}; the time is known after the first training ({pace})"
    return f"to go: {left}, about {duration(to_go.seconds)} of search at the recent pace ({pace})"


def duration(seconds: float) -> str:
    """A time to go, in the unit that reads best: seconds, minutes, then hours."""
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
