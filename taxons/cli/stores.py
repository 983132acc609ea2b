"""The commands that read stores: ``status``, ``verify``, ``report``, ``view``; and
``upgrade``, which rewrites one in today's format."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from taxons.core.job import NAME_PATTERN, JobError
from taxons.io.store import StoreError, is_store, stores_under

if TYPE_CHECKING:  # torch comes with them: imported by the commands that run a search
    pass

from taxons.cli.common import (
    duration,
    fail,
    fail_now,
    percent,
    to_go_line,
)


@click.command(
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
    from taxons.tools.status import TIME_PARTS, provenance_lines, status_of_many, store_status

    if store_dir.is_dir() and not is_store(store_dir):
        stores = stores_under(store_dir)
        if stores:
            _status_of_many(store_dir, status_of_many(stores), as_json)
            return
    try:
        s = store_status(store_dir, at)
    except (StoreError, JobError) as exc:
        fail(str(exc))
    if as_json:
        click.echo(json.dumps(s.as_json()))
    else:
        for p in s.at:
            click.echo(
                f"after {p['generation']} generations: archive {p['archive_size']}, "
                f"coverage {percent(p['coverage'])}"
            )
        summary, who = s.summary, s.identity
        click.echo(
            f"{store_dir}: {who['method']} on {who['environment']} (seed {who['seed']}), "
            f"generation {summary['generation']} of {s.generations} ({s.state}), "
            f"{summary['evaluations']} evaluations, "
            f"archive {summary['archive_size']}, coverage {percent(summary['coverage'])}"
        )
        seconds = s.time["seconds"]
        if seconds > 0:
            shares = ", ".join(
                f"{part} {100 * s.time[part] / seconds:.1f} %"
                for part in TIME_PARTS
                if s.time[part] > 0
            )
            click.echo(f"search time {seconds:.1f} s: {shares}")
        if s.to_go and s.to_go.generations:
            click.echo(to_go_line(s.to_go))
        for line in provenance_lines(s.provenance):
            click.echo(line)
        if s.checkpoint_problem:
            fail(f"{s.checkpoint_problem}; 'taxons resume' refuses it", code=1)
    # the --at values the store has not reached, each named, after the ones it has
    for g in s.beyond:
        done = s.summary["generation"]
        click.echo(
            f"taxons: error: {store_dir}: --at {g}: the store has {done} generations", err=True
        )
    if s.beyond:
        sys.exit(2)
    if s.checkpoint_problem:
        sys.exit(1)


def _status_of_many(root: Path, many: dict, as_json: bool) -> None:
    """Prints every store's row; exits 1 where a store could not be read (each named on
    stderr), so that a script sees it."""
    rows = many["stores"]
    unreadable = [row for row in rows if "error" in row]
    if as_json:
        click.echo(json.dumps(many))
        if unreadable:
            sys.exit(1)
        return
    for row in rows:
        if "error" in row:
            click.echo(f"taxons: error: {row['error']}", err=True)
            continue
        cov = "n/a" if row["coverage"] is None else f"{row['coverage']:.2f}%"
        click.echo(
            f"{row['store']}: generation {row['generation']} of {row['generations']} "
            f"({row['state']}), coverage {cov}, {row['seconds'] / 60:.1f} min of search"
            + (f", about {duration(row['seconds_to_go'])} to go" if row["seconds_to_go"] else "")
        )
    finished = sum(1 for r in rows if r.get("generation", -1) >= r.get("generations", 0))
    done, todo = many["generations_done"], many["generations"]
    click.echo(
        f"{root}: {len(rows)} stores, {finished} finished; {done} of {todo} generations "
        f"({100 * done / max(todo, 1):.0f} %)"
        + (f"; {len(unreadable)} unreadable" if unreadable else "")
    )
    if unreadable:
        sys.exit(1)


@click.command(epilog="Example: taxons verify store/maze --replay 20")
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
        fail(str(exc))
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


@click.command(epilog="Example: taxons upgrade store/maze")
@click.argument("store_dir", type=click.Path(path_type=Path))
def upgrade(store_dir: Path) -> None:
    """Rewrite a store of an older format in today's: format 1 (HDF5 2.0 alone reads it) becomes
    2, which HDF5 1.10 and later read (h5ls, h5dump, older h5py, other languages). The same
    datasets, values and attributes; the run resumes as before. A store already in today's
    format is left as it is; a failed upgrade leaves the store as it was."""
    from taxons.io.store import FORMAT_VERSION, Store

    try:
        old = Store.upgrade(store_dir)
    except StoreError as exc:
        fail(str(exc))
    if old == FORMAT_VERSION:
        click.echo(f"{store_dir}: already format {FORMAT_VERSION}; nothing to do")
    else:
        click.echo(
            f"{store_dir}: format {old} rewritten as format {FORMAT_VERSION}, which HDF5 1.10 "
            "and later read"
        )


@click.command(epilog="Example: taxons report store/paper-maze --out docs/results/paper-maze")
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
@click.option(
    "--against",
    metavar="METHOD",
    default=None,
    help="Test METHOD against each other method only, Holm over those pairs (the paper's tests "
    "are TAXONS against each) [default: every pair].",
)
@click.option(
    "--at",
    metavar="G",
    type=click.IntRange(min=1),
    default=None,
    help="Count every run after G generations, and keep its digest cut there (a run "
    "with fewer is refused) [default: the shortest run's].",
)
def report(
    paths: tuple[Path, ...],
    out: Path,
    heatmap: Path | None,
    compare: str | None,
    against: str | None,
    at: int | None,
) -> None:
    """Figures, tables and statistics of the stores, campaign directories or campaign files
    in PATHS, or of run digests (the runs/*.run.npz an earlier report wrote, one per run: a
    report made again, or extended by new seeds, without the stores)."""
    from taxons.io.digest import DigestError
    from taxons.tools.report import ReportError, find_stores, write_report

    if compare is not None and not re.fullmatch(NAME_PATTERN, compare):
        fail(
            f"--compare: must be letters, digits, '.', '_' or '-' (it names files), got {compare!r}"
        )
    try:
        stores = find_stores(list(paths))
        written = write_report(
            stores, out, heatmap=heatmap, compare=compare, against=against, at=at
        )
    except (JobError, ReportError, DigestError) as exc:
        fail(str(exc))
    except (FileNotFoundError, StoreError) as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"{out}: cannot write the report: {exc.strerror or exc}")
    click.echo(f"report of {len(stores)} runs: {written}")


def _window_size(ctx, param, value: str) -> tuple[int, int]:
    match = re.fullmatch(r"([1-9][0-9]{2,4})x([1-9][0-9]{2,4})", value)
    if match is None:
        raise click.BadParameter(f"expected WIDTHxHEIGHT in points, e.g. 2400x1300, got {value!r}")
    return int(match[1]), int(match[2])


@click.command(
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
    from taxons.io.recording import SNAPSHOT_EVERY, world_panels_note
    from taxons.tools.view import ViewerError, show_store

    try:
        address, generations, snapshot = show_store(
            store_dir, at=at, screenshot=screenshot, window=window
        )
    except (StoreError, ValueError) as exc:
        fail(str(exc))
    except ViewerError as exc:
        fail_now(str(exc))
    if screenshot is not None:
        click.echo(f"{screenshot}: {store_dir} after {generations} generations")
    else:
        click.echo(
            f"{store_dir}: open in the rerun viewer at {address}, after {generations} "
            "generations, paused (press play, or drag the time cursor at the bottom)"
        )
    if snapshot != generations - 1:
        click.echo(
            f"note: {world_panels_note(snapshot, SNAPSHOT_EVERY)}; the time series show "
            f"#{generations - 1} (--at {snapshot + 1} shows every panel at #{snapshot})",
            err=True,
        )
