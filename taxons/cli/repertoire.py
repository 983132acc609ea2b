"""The commands that use a finished repertoire: ``export``, ``replay``, ``reach``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np

from taxons.core.job import JobError
from taxons.envs.extras import ground_truth_axes
from taxons.envs.registry import UnknownEnvironmentError
from taxons.io.checkpoint import CheckpointError
from taxons.io.store import StoreError

if TYPE_CHECKING:  # torch comes with them: imported by the commands that run a search
    pass

from taxons.cli.common import (
    fail,
    fail_now,
)


def _repertoire(store_dir: Path):
    from taxons.tools.repertoire import Repertoire

    try:
        # the job is parsed as it opens: a text that does not parse is one line too
        return Repertoire(store_dir)
    except (StoreError, JobError) as exc:
        fail(str(exc))


def _parse_range(text: str) -> tuple[int, int]:
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            return int(lo), int(lo) + 1
        return int(lo or 0), int(hi) if hi else 2**31
    except ValueError:
        raise click.BadParameter(f"expected G, A:B, A: or :B, got {text!r}") from None


@click.command(epilog="Example: taxons export store/maze --to out/ --generations 900:1000")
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
    rep = _repertoire(store_dir)
    try:
        span = _parse_range(generations) if generations else None
        chosen = [int(i) for i in indices.split(",")] if indices else None
    except (click.BadParameter, ValueError) as exc:
        fail(f"--generations/--indices: {exc}")
    try:
        written = rep.export(out, generations=span, indices=chosen, replace=force)
    except UnknownEnvironmentError as exc:
        fail(f"{store_dir}: {exc}")
    except ValueError as exc:
        fail(f"--generations {generations}: {exc}")
    except IndexError as exc:
        fail(str(exc.args[0]))
    except FileExistsError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"{out}: cannot write the export: {exc.strerror or exc}")
    n = written["policies"]
    click.echo(f"exported {n} {'policy' if n == 1 else 'policies'} to {out} (see {out / 'README'})")


@click.command(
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
        fail(f"{path}: exists; use --force to overwrite it, or --recording another file")
    if recording is not None and not recording.parent.is_dir():
        fail(f"{recording}: no such directory {recording.parent}")
    rep = _repertoire(store_dir)
    try:
        result = rep.replay_to(index, path)
    except IndexError as exc:
        fail(str(exc.args[0]))
    except UnknownEnvironmentError as exc:
        fail(f"{store_dir}: {exc}")
    except OSError as exc:
        fail_now(str(exc))
    units, _ = ground_truth_axes(rep.job.environment.name)
    x, y = result.position
    click.echo(
        f"policy {index}: final position ({x:.4g}, {y:.4g}) {units}; "
        + (
            "the same frame and position as stored"
            if result.same
            else "DIFFERS from the stored outcome"
        )
        + f"; recording {path} (open it with: rerun {path})"
    )
    if not result.same:
        sys.exit(1)


@click.command(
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
    from taxons.tools.repertoire import load_goal_image

    if sum(x is not None and x is not False for x in (goal, goal_position, grid_eval)) != 1:
        fail("give exactly one of --goal IMAGE, --goal-position X Y, --evaluate")
    rep = _repertoire(store_dir)
    out = out or store_dir / "reach"
    units, _ = ground_truth_axes(rep.job.environment.name)
    try:
        # the last checkpoint's network, read (and checked) before anything is made
        rep.autoencoder  # noqa: B018
        if grid_eval:
            result, figure = rep.reaching_figure(cells, out)
            errors = result["errors"]
            dropped = cells * cells - len(errors)
            left = f", {dropped} inside obstacles left out" if dropped else ""
            click.echo(
                f"{len(errors)} goals of a {cells}x{cells} grid{left}: distance from goal to "
                f"reached, mean {errors.mean():.4g}, median {np.median(errors):.4g} {units} "
                f"(bounds {rep.bounds.tolist()}); heatmap {figure}"
            )
            return
        notes: list[str] = []
        frame = load_goal_image(goal, notes) if goal is not None else rep.goal_frame(goal_position)
        for note in notes:
            click.echo(f"taxons: note: {note}", err=True)
        result = rep.reach(frame, goal_position)
        name = goal.stem if goal is not None else "{:g}_{:g}".format(*goal_position)
        saved, goal_saved = rep.save_reached(result, frame, out, name=name)
    except (ValueError, OSError, CheckpointError) as exc:
        fail(str(exc))
    x, y = result.reached
    missed = "" if result.miss() is None else f", {result.miss():.4g} {units} from the goal"
    click.echo(
        f"policy {result.index}: reached ({x:.4g}, {y:.4g}) {units}{missed}; final frame "
        f"{saved}, goal {goal_saved}"
    )
