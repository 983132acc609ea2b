"""rerun recordings of a run: ``STORE/run.rrd``, on a ``generation`` timeline.

Entity paths (and what the default blueprint shows):

- ``metrics/coverage``, ``metrics/archive_size``, ``metrics/evaluations``,
  ``metrics/ae_loss`` (scalars; the loss at training generations only, and under
  ``metrics/ae_loss/jump`` the trainings whose loss rose over 3x, under
  ``metrics/ae_loss/undone`` those the divergence guard undid): one plot each but the
  evaluations';
- ``selection/novelty/{mean,max}``, ``selection/surprise/{mean,max}`` (the population's; the
  surprise in the generations that select by it, the only ones that compute it), a plot each,
  and ``selection/metric`` (0 novelty, 1 surprise, 2 random) drawn as points;
- ``world/map`` (the environment's picture in ground-truth units: the maze's walls, or the
  arena's outline), ``world/axes`` (labelled x and y arrows on two edges and the bounds' corners),
  ``world/start`` (where the robot or the object starts, labelled), ``world/repertoire``
  (every archived policy's ground-truth (x, y), points of a radius of 1/150 of the bounds'
  span, coloured by their direction from the start, dark near it) and ``world/coverage`` (the
  coverage grid, reached cells in see-through green, scaled onto the map): the "repertoire"
  and "coverage grid" views, each over the map and axes, fitted to the bounds, y down on the
  maze and up elsewhere, as the frames show it;
- ``latent/pca``: the archive's outcome descriptors projected on their first two principal
  components (re-fitted each time: after a training the space itself changes), in the
  repertoire's colours, and ``latent/spread``: each descriptor dimension's std / (|mean| +
  std) across the archive (``latent/spread/code``), and a grey bar of 1 after them that fixes
  the chart's scale (``latent/spread/scale``; a collapsed code shows as bars near 0, which the
  projection hides);
- ``frames/comparison``: the first few final frames of the generation's population (top row)
  above the autoencoder's reconstructions of them (bottom row; methods with an autoencoder);
- ``notes``: what the panels mean for this run's method (NT's network never trains).

Scalars are logged every generation; the archive, the projection, the grid and the frames every
``every`` generations (10) and at the last one, which keeps a 1000-generation recording small
and the cost per generation low (``benchmarks/recording_overhead.py`` measures it).

A resumed run writes ``STORE/run-2.rrd``, ``run-3.rrd``, ... with the same recording id, so
``rerun STORE/*.rrd`` opens one recording whose timeline runs on from where the first stopped
(a run killed mid-generation may have logged its last generation twice: the later wins).
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import sys
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage_grid
from taxons.core.search import Archive, GenerationReport
from taxons.envs.environment import (
    arena_picture,
    arena_style,
    ground_truth_axes,
    obstacle_map,
    start_position,
)
from taxons.util.fds import quiet_output

__all__ = [
    "Recorder",
    "ViewerError",
    "direction_colours",
    "finalise_recordings",
    "flush_recording",
    "import_rerun",
    "log_world",
    "recording_path",
    "recordings_of",
    "relative_spread",
    "show",
    "show_store",
    "write_replay",
]

APPLICATION_ID = "taxons"
FRAMES_SHOWN = 4
#: generations between two snapshots of the world panels (:class:`Recorder`'s default)
SNAPSHOT_EVERY = 10
# rerun's file writer reports a failed write (a full disk) from its own thread, in two or
# three log lines of its own, and then stops; the Recorder finds that out at its next flush
# and raises it as one OSError, which the CLI reports in one line with what to do
RERUN_LOG_FILTER = "warn,re_log_encoding::rrd=off,re_sdk::recording_stream=off"
FLUSH_TIMEOUT = 30.0  # seconds; see Recorder.flush


def import_rerun():
    """``import rerun``, with rerun's own file-sink log lines off unless ``RUST_LOG`` is set.

    rerun reads ``RUST_LOG`` once, when its bindings load, so this must run before anything
    else imports rerun in the process.
    """
    os.environ.setdefault("RUST_LOG", RERUN_LOG_FILTER)
    import rerun

    return rerun


def _known_bounds(bounds) -> np.ndarray | None:
    """The bounds as an array, or None where the environment has no ground truth (None or NaN,
    as a store records it)."""
    return None if bounds is None or np.isnan(bounds).any() else np.asarray(bounds)


def recording_path(store: Path) -> Path:
    """The next recording file of ``store``: ``run.rrd``, then ``run-2.rrd``, ..."""
    path, k = store / "run.rrd", 1
    while path.exists():
        k += 1
        path = store / f"run-{k}.rrd"
    return path


# the last bytes of a finished .rrd: rerun writes this footer (its index) when a file sink
# closes; a process killed before that leaves a file that the viewer and `rrd print` read but
# `rrd verify` rejects ("Missing RRD footer")
RRD_FOOTER_MAGIC = b"RRF2FOOT"

#: seconds a viewer's loading may stand still short of the generation asked before the
#: recordings are taken as cut short
STALLED_LOAD = 15.0


def finalise_recordings(store: Path) -> list[Path]:
    """Gives every ``run*.rrd`` of ``store`` that has no footer one, in place.

    A SIGKILL leaves the recording without the footer that rerun writes on close, and nothing
    can write it then. So ``taxons resume`` calls this before it records on: ``rerun rrd
    merge`` reads the unfinished file (everything up to the last whole message), writes a
    finished copy beside it, and the copy replaces it. The recording id stays, so the files
    still open as one recording.

    Returns:
        The files finalised. One that rerun cannot read is left as it was (and not returned).
    """
    import subprocess
    import sys

    finalised = []
    for path in recordings_of(store):
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 16))
            if RRD_FOOTER_MAGIC in f.read():
                continue
        partial = path.with_name(path.name + ".finalising")
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "rerun",
                "rrd",
                "merge",
                "--continue-on-error",
                str(path),
                "-o",
                str(partial),
            ],
            capture_output=True,
            env={**os.environ, "RUST_LOG": "error"},
        )
        if done.returncode or not partial.exists():
            partial.unlink(missing_ok=True)
            continue
        os.replace(partial, path)
        finalised.append(path)
    return finalised


def _world_view(layer: str, name: str, bounds: np.ndarray | None, y_down: bool):
    """A view of ``world/LAYER`` over the map, axes and start, fitted to the bounds."""
    import rerun.blueprint as rrb

    fit = None
    if bounds is not None:
        (x0, x1), (y0, y1) = bounds
        # a margin for the axes' labels; where y points up the world is drawn flipped
        mx, my = 0.08 * (x1 - x0), 0.08 * (y1 - y0)
        ys = (y0 - my, y1 + my) if y_down else (-y1 - my, -y0 + my)
        fit = rrb.VisualBounds2D(x_range=(x0 - mx, x1 + mx), y_range=ys)
    # the root as origin: a view's origin is its frame of reference, so a flip logged on world
    # itself would not apply
    return rrb.Spatial2DView(
        origin="/",
        contents=[
            "/world/map",
            "/world/outline",
            "/world/axes/**",
            "/world/start",
            f"/world/{layer}",
        ],
        name=name,
        visual_bounds=fit,
    )


def _axes_words(units: str, y_down: bool) -> str:
    """How a world view's title names its axes: "x, y in m", "x, y in world units, y down"."""
    return f"x, y in {units}" + (", y down" if y_down else "")


def _blueprint(
    bounds: np.ndarray | None = None,
    y_down: bool = False,
    generations: int | None = None,
    units: str = "world units",
):
    import rerun.blueprint as rrb

    # the units in the world views' titles: as the arrows' labels they were cut at the view's
    # edge ("(world units)") and hard to read on the arrows' colours
    axes = _axes_words(units, y_down)

    # every time series from generation 0 to the budget, whatever its first point: each had
    # fitted its own data (the loss from the first training, surprise from its first use), so
    # events at one generation stood at different places in each panel
    axis = None
    if generations:
        axis = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seq=0),
                end=rrb.TimeRangeBoundary.absolute(seq=generations - 1),
            ),
        )

    # one quantity per plot: evaluations (hundreds of thousands), coverage (%) and the loss
    # (1e-3) on one axis made all but the first flat lines at 0; the evaluations (the
    # generation times the population) are logged but not shown
    progress = [
        rrb.TimeSeriesView(origin=f"metrics/{name}", name=title, axis_x=axis)
        for name, title in (
            ("coverage", "coverage (%)"),
            ("archive_size", "archive size"),
            ("ae_loss", "autoencoder loss (MSE; x: a jump of over 3x, o: undone by the guard)"),
        )
    ]
    selection = [
        rrb.TimeSeriesView(
            origin="selection/novelty", name="novelty (population mean, max)", axis_x=axis
        ),
        rrb.TimeSeriesView(
            origin="selection/surprise", name="surprise (population mean, max)", axis_x=axis
        ),
        rrb.TimeSeriesView(
            origin="selection/metric",
            name="metric chosen (0 novelty, 1 surprise, 2 random)",
            axis_x=axis,
            axis_y=rrb.ScalarAxis(range=(-0.2, 2.2), zoom_lock=True),
        ),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*progress, *selection, row_shares=[3, 3, 3, 3, 3, 2]),
            rrb.Vertical(
                _world_view(
                    "repertoire",
                    f"repertoire: final positions ({axes}), coloured by direction from the start",
                    bounds,
                    y_down,
                ),
                rrb.Horizontal(
                    rrb.Spatial2DView(
                        origin="latent/pca",
                        name="outcome space (PCA of the codes), same colours",
                    ),
                    rrb.BarChartView(
                        origin="latent/spread",
                        name="code spread: std/(|mean|+std) per dimension, and a bar of 1 (scale)",
                    ),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(
                    origin="frames",
                    name="first 4 of the population: final frames (top), reconstructions",
                ),
                rrb.TextDocumentView(origin="notes", name="about this run"),
                _world_view("coverage", f"coverage grid: cells reached ({axes})", bounds, y_down),
                row_shares=[2, 1, 4],
            ),
            column_shares=[2, 3, 2],
        ),
        collapse_panels=True,
    )


def direction_colours(positions: np.ndarray, start, bounds: np.ndarray) -> np.ndarray:
    """uint8 (N, 3) colours of outcomes: the hue the direction from ``start`` to each, the
    brightness its distance (dark near the start), so that the projection of the codes, drawn
    in the same colours, can be read against the ground truth."""
    import matplotlib.colors

    d = np.asarray(positions, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    hue = (np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi)) % 1.0
    reach = float(np.max(bounds[:, 1] - bounds[:, 0]))
    value = 0.35 + 0.65 * np.clip(np.linalg.norm(d, axis=1) / (0.5 * reach), 0, 1)
    hsv = np.stack([hue, np.full_like(hue, 0.85), value], axis=1)
    return (matplotlib.colors.hsv_to_rgb(hsv) * 255).astype(np.uint8)


def relative_spread(codes: np.ndarray) -> np.ndarray:
    """Each code dimension's std / (|mean| + std) over ``codes``: about 1 for a dimension
    spread around 0, near 0 for one stuck at a value (a collapsed code), whatever the code's
    scale."""
    std = codes.std(axis=0)
    return std / np.maximum(np.abs(codes.mean(axis=0)) + std, 1e-12)


class Recorder:
    """Logs a run's generations to a rerun recording.

    Args:
        store: the run's directory; the file is :func:`recording_path` of it.
        run_id: the store's ``run_id``: every session of one run logs into the recording it
            names.
        environment: the environment name (the maze gets its walls under the repertoire).
        bounds: the ground-truth bounds, or None.
        grid: the coverage grid's cells per side.
        viewer: None (file only), ``"spawn"`` (start a viewer), or a ``rerun+http://`` address
            of a running viewer; the file is written in every case.
        every: generations between two logs of the archive, projection, grid and frames.
        reconstruct: the run's autoencoder's reconstruction of a batch of frames, shown under
            them; None for methods without an autoencoder.
        method: the run's method, for the note on what its panels show.
        options: the job's environment options, with which the arena's picture is drawn.
        generations: the run's budget: every time series panel spans generation 0 to it.
        trained: whether the run's autoencoder has trained yet (a resumed run's may have).
    """

    def __init__(
        self,
        *,
        store: Path,
        run_id: str,
        environment: str,
        bounds: np.ndarray | None,
        grid: int,
        viewer: str | None = None,
        every: int = SNAPSHOT_EVERY,
        reconstruct: Callable[[np.ndarray], np.ndarray] | None = None,
        method: str = "",
        options: dict | None = None,
        generations: int | None = None,
        trained: bool = False,
    ):
        rr = import_rerun()
        self.reconstruct = reconstruct
        self.trained = trained
        self.last_loss = float("nan")

        self.rr = rr
        self.path = recording_path(store)
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.UUID(run_id))
        sinks = [rr.FileSink(str(self.path))]
        if viewer == "spawn":
            self.stream.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        elif viewer is not None:
            sinks.append(rr.GrpcSink(viewer))
        self.bounds = _known_bounds(bounds)
        units, y_down = ground_truth_axes(environment)
        self.stream.set_sinks(
            *sinks, default_blueprint=_blueprint(self.bounds, y_down, generations, units)
        )
        start = start_position(environment)
        self.grid = grid
        self.every = every
        # the repertoire's points sized from the bounds: 2 world units on the 600-unit maze,
        # which in metres (ant, kuka) were discs hiding the whole arena
        span = (
            float(np.max(self.bounds[:, 1] - self.bounds[:, 0])) if self.bounds is not None else 1
        )
        self.point_radius = span / 150
        # the points' colours are directions from the start (the bounds' centre where the
        # environment declares none)
        self.colour_origin = (
            start if start is not None or self.bounds is None else self.bounds.mean(axis=1)
        )
        if self.bounds is not None:
            log_world(self.stream, rr, environment, self.bounds, options=options)
            if start is not None:
                self.stream.log(
                    "world/start",
                    rr.Points2D(
                        [start],
                        radii=span / 60,
                        colors=[[255, 255, 255]],
                        labels=["start"],
                        show_labels=True,
                    ),
                    static=True,
                )
            (x0, x1), (y0, y1) = self.bounds
            # the grid's cells in world units, on the map
            self.stream.log(
                "world/coverage",
                rr.Transform3D(
                    translation=[x0, y0, 0], scale=[(x1 - x0) / grid, (y1 - y0) / grid, 1]
                ),
                static=True,
            )
        # the metric a generation chose is a choice, not a quantity: points, not a ramp
        self.stream.log("selection/metric", rr.SeriesPoints(marker_sizes=[3.0]), static=True)
        self.stream.log(
            "metrics/ae_loss/jump",
            rr.SeriesPoints(markers=["cross"], marker_sizes=[6.0], colors=[[255, 60, 60]]),
            static=True,
        )
        self.stream.log(
            "metrics/ae_loss/undone",
            rr.SeriesPoints(markers=["circle"], marker_sizes=[6.0], colors=[[255, 160, 0]]),
            static=True,
        )
        # logged with each snapshot (not static, which would hide the snapshot's line): the
        # world panels are logged every `every` generations, and a cursor between two shows
        # the earlier one; the note says which
        self.note = _run_note(method, reconstruct)
        self.method = method

    @classmethod
    def for_run(cls, run, *, viewer: str | None = None) -> Recorder:
        """The recorder of an open :class:`taxons.run.session.Run`: its store's recording, the
        map of its environment, its autoencoder's reconstructions where its method has one. A run
        resumed after a kill first gets its earlier recording closed (a footer written)."""
        from taxons.core.methods import METHODS

        if run.started_at:
            finalise_recordings(run.path)
        job = run.job
        return cls(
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

    def log_run(self, run, report: GenerationReport) -> None:
        """Logs ``report``, a generation of ``run``."""
        self.log(report, run.state.archive, last=report.generation + 1 >= run.job.generations)

    def log(self, report: GenerationReport, archive: Archive, *, last: bool = False) -> None:
        """Logs generation ``report.generation``, whose repertoire is ``archive``."""
        rr, log = self.rr, self.stream.log
        self.stream.set_time("generation", sequence=report.generation)
        log("metrics/coverage", rr.Scalars(report.coverage))
        log("metrics/archive_size", rr.Scalars(report.archive_size))
        log("metrics/evaluations", rr.Scalars(report.evaluations))
        if not np.isnan(report.ae_loss):
            self.trained = True
            log("metrics/ae_loss", rr.Scalars(report.ae_loss))
            # a training that throws the network off (docs/notebook): marked where it lands
            if report.ae_loss > 3 * self.last_loss:
                log("metrics/ae_loss/jump", rr.Scalars(report.ae_loss))
            if report.ae_undone:
                log("metrics/ae_loss/undone", rr.Scalars(report.ae_loss))
            else:  # an undone training left the network as it was
                self.last_loss = report.ae_loss
        log("selection/metric", rr.Scalars(report.metric))
        for name, values in (("novelty", report.novelty), ("surprise", report.surprise)):
            if values is not None and len(values):
                log(f"selection/{name}/mean", rr.Scalars(float(np.mean(values))))
                log(f"selection/{name}/max", rr.Scalars(float(np.max(values))))
        if report.generation % self.every == 0 or last:
            self._log_archive(archive, report)

    def _log_archive(self, archive: Archive, report: GenerationReport) -> None:
        rr, log = self.rr, self.stream.log
        positions = archive.all_positions()
        colours = None
        if self.bounds is not None and len(positions):
            colours = direction_colours(positions, self.colour_origin, self.bounds)
            log("world/repertoire", rr.Points2D(positions, radii=self.point_radius, colors=colours))
            # rows are y cells, columns x cells; a reached cell green and see-through enough
            # to show the map under it, one not reached clear
            cells = (coverage_grid(positions, self.bounds, self.grid) > 0).T
            overlay = np.zeros((*cells.shape, 4), np.uint8)
            overlay[cells] = (40, 170, 60, 170)
            log("world/coverage", rr.Image(overlay))
        latents = archive.latents
        finite = latents[np.isfinite(latents).all(axis=1)] if len(latents) else latents
        if len(finite) >= 3 and finite.shape[1] >= 2:
            centred = finite - finite.mean(axis=0)
            _, _, vt = np.linalg.svd(centred, full_matrices=False)
            # the repertoire's colours where each code has its position
            same = colours is not None and len(finite) == len(latents) == len(colours)
            log(
                "latent/pca",
                rr.Points2D(
                    centred @ vt[:2].T,
                    radii=0.02 * _spread(centred),
                    colors=colours if same else None,
                ),
            )
            # beside the projection, which magnifies even a collapsed code into a cloud: each
            # dimension's spread relative to where it sits, near 0 everywhere when the code
            # has collapsed; a grey bar of 1 after them fixes the chart's scale (rerun scales a
            # bar chart to its tallest bar, which made a collapsed code look healthy), in a
            # colour of its own so that it is not read as one more dimension
            spread = relative_spread(finite)
            log("latent/spread/code", rr.BarChart(spread, color=[150, 90, 200]))
            log(
                "latent/spread/scale",
                rr.BarChart([1.0], abscissa=[len(spread) + 0.5], color=[150, 150, 150]),
            )
        if report.frames is not None:
            shown = report.frames[:FRAMES_SHOWN]
            rows = [np.concatenate(list(shown), axis=1)]
            if self.reconstruct is not None:
                rows.append(np.concatenate(list(self.reconstruct(shown)), axis=1))
            log("frames/comparison", rr.Image(np.concatenate(rows, axis=0)))
        snapshot = (
            f"The repertoire, the outcome space, the code spread, the frames and the coverage "
            f"grid show generation {report.generation} (#{report.generation}): they are logged "
            f"every {self.every} generations and at the last."
        )
        if self.reconstruct is not None and not self.trained and self.method != "nt":
            snapshot += " No training yet: the reconstructions are an untrained decoder's."
        log("notes", rr.TextDocument(f"{self.note}\n\n{snapshot}"))
        # the file writer runs on its own thread and a failed write only shows here: at every
        # archive log (a few kB queued, so waiting for it costs little), not at the end of the run
        self.flush()

    def flush(self) -> None:
        """Waits until the file holds everything logged so far.

        Raises:
            OSError: the file could not be written (``ENOSPC`` when its disk is full): rerun's
                writer has stopped, and nothing logged after it reaches the file. Leave the
                process with ``os._exit`` then: rerun 0.46 flushes its streams again at
                interpreter exit and, its writer gone, most often waits there for ever (11 of
                15 processes in a test of it).
        """
        flush_recording(self.stream, self.path)

    def close(self) -> None:
        self.flush()
        self.stream.disconnect()


def _run_note(method: str, reconstruct) -> str:
    if method == "nt":
        return (
            "NT: the autoencoder is never trained. Its codes are a random network's, so there "
            "is no loss to plot, and the reconstructions are an untrained decoder's."
        )
    if reconstruct is None:
        return f"{method or 'this method'}: no autoencoder; no codes, loss or reconstructions."
    return (
        "The autoencoder trains every train_interval generations; the codes, the projection "
        "and the reconstructions are the latest network's."
    )


def flush_recording(stream, path: Path) -> None:
    """Waits until ``path`` holds everything ``stream`` logged; see :meth:`Recorder.flush`.

    Raises:
        OSError: rerun's file writer for ``path`` has stopped (``ENOSPC`` when its disk is full).
    """
    try:
        # a bound on the wait, which by default is for ever: when the disk fills, rerun 0.46
        # sometimes waits for ever on its stopped writer (2 of 3 processes in a test) where
        # it most often says at once that the writer stopped; a few kB reach a working disk
        # within seconds
        stream.flush(timeout_sec=FLUSH_TIMEOUT)
    except RuntimeError as exc:
        # rerun says only that its writer stopped, not why; a full disk is the usual cause
        # ("Flush timed out" or "File-writer thread shut down prematurely")
        if shutil.disk_usage(path.parent).free < 1 << 20:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from exc
        raise OSError(f"writing the recording {path} failed: {exc}") from exc


def log_world(
    stream,
    rr,
    environment: str,
    bounds: np.ndarray,
    root: str = "world",
    options: dict | None = None,
) -> None:
    """Logs the ground-truth space's picture and axes under ``root`` (static); ``options`` are
    the job's environment options, with which the arena's picture is drawn.

    ``root/map`` is the maze's walls (one pixel per world unit, so positions fall on the
    picture as they are) or the arena seen from above (the ant's floor, the kuka's table, from
    the environment's ``arena_picture``), with ``root/outline`` its bounds; ``root/axes`` two
    labelled arrows along x and y on the edges that meet at the bounds' first corner, and both
    corners' coordinates, since rerun's 2-D views draw no axes of their own. Where y points up
    (the ant, the kuka), ``root`` is flipped so that the view shows what the frames show.
    """
    (x0, x1), (y0, y1) = bounds
    units, y_down = ground_truth_axes(environment)
    if not y_down:
        stream.log(root, rr.Transform3D(scale=[1, -1, 1]), static=True)
    # one pixel per ground-truth unit where the bounds are that large (the maze: positions
    # fall on the picture as they are), else 500 pixels placed over the bounds
    span = max(x1 - x0, y1 - y0)
    side = int(round(span)) if span >= 100 else 500
    walls = obstacle_map(environment, side)
    if walls is not None:
        image = np.where(walls[:, :, None] > 0, 40, 245).astype(np.uint8).repeat(3, axis=2)
        if side != span or x0 != 0 or y0 != 0:
            stream.log(
                f"{root}/map",
                rr.Transform3D(
                    translation=[x0, y0, 0], scale=[(x1 - x0) / side, (y1 - y0) / side, 1]
                ),
                static=True,
            )
        stream.log(f"{root}/map", rr.Image(image), static=True)
    else:
        floor, region = arena_style(environment)
        # the arena from above (else its floor's colour) as an image over the bounds, so the
        # points sit on the arena as the frames show it, not on the viewer's black
        picture = arena_picture(environment, 500, options)
        if picture is not None:
            # faded towards white: the robot in its start pose (the ant is some 1.5 m across)
            # is a background here, and at full colour it hid the outcomes near the start
            picture = (0.35 * picture + 0.65 * 255).astype(np.uint8)
        if picture is None and floor is not None:
            picture = np.full((2, 2, 3), floor, np.uint8)
        if picture is not None:
            rows, columns = picture.shape[:2]
            stream.log(
                f"{root}/map",
                rr.Transform3D(
                    translation=[x0, y0, 0], scale=[(x1 - x0) / columns, (y1 - y0) / rows, 1]
                ),
                static=True,
            )
            stream.log(f"{root}/map", rr.Image(picture), static=True)
        mins, sizes, colours, labels = [[x0, y0]], [[x1 - x0, y1 - y0]], [[120, 120, 120]], [""]
        if region is not None:
            (r0, r1), (s0, s1) = region
            mins.append([r0, s0])
            sizes.append([r1 - r0, s1 - s0])
            colours.append([200, 90, 40])
            labels.append("episode ends here")
        stream.log(
            f"{root}/outline",
            rr.Boxes2D(
                mins=mins,
                sizes=sizes,
                colors=colours,
                labels=labels if region is not None else None,
                show_labels=region is not None,
            ),
            static=True,
        )
    span = max(x1 - x0, y1 - y0)
    stream.log(
        f"{root}/axes",
        rr.Arrows2D(
            # from the middles of two edges: rerun puts a label at the arrow's start, and at
            # the corner it would sit on the corner's coordinates
            origins=[[x0 + 0.375 * (x1 - x0), y0], [x0, y0 + 0.375 * (y1 - y0)]],
            vectors=[[0.25 * (x1 - x0), 0], [0, 0.25 * (y1 - y0)]],
            labels=["x", "y"],
            # dark enough for the label's white text, which rerun draws on the arrow's colour
            colors=[[170, 70, 10], [20, 90, 180]],
            radii=span / 400,
            show_labels=True,
        ),
        static=True,
    )
    stream.log(
        f"{root}/axes/corners",
        rr.Points2D(
            [[x0, y0], [x1, y1]],
            labels=[f"({x0:g}, {y0:g})", f"({x1:g}, {y1:g})"],
            radii=span / 150,
            colors=[[230, 230, 230]],
            show_labels=True,
        ),
        static=True,
    )


def write_replay(
    path: Path,
    *,
    environment: str,
    bounds: np.ndarray | None,
    frame: np.ndarray,
    stored_frame: np.ndarray,
    trajectory: np.ndarray | None,
    options: dict | None = None,
) -> None:
    """Writes a replayed policy's recording to ``path``, with a blueprint of its own
    (``options``: the job's environment options, for the arena's picture).

    ``replay/world``: the trajectory (``replay/world/trajectory``) and the position along it
    (``replay/world/position``, on a ``step`` timeline) over the environment's map and axes, in
    ground-truth units; ``replay/final_frame`` and ``replay/stored_frame``: the replayed and the
    archived final frames, each in a view of its own (in pixels, which are not world units).

    Raises:
        OSError: the file could not be written.
    """
    rr = import_rerun()
    import rerun.blueprint as rrb

    stream = rr.RecordingStream("taxons-replay")
    world = []
    if bounds is not None and not np.isnan(bounds).any():
        units, y_down = ground_truth_axes(environment)
        axes = _axes_words(units, y_down)
        world = [
            rrb.Spatial2DView(
                origin="/",
                contents=["/replay/world/**"],
                name=f"trajectory (ground truth; {axes})",
            )
        ]
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            *world,
            rrb.Vertical(
                rrb.Spatial2DView(origin="replay/final_frame", name="final frame, replayed"),
                rrb.Spatial2DView(origin="replay/stored_frame", name="final frame, as stored"),
            ),
            column_shares=[2, 1] if world else None,
        ),
        collapse_panels=True,
    )
    stream.save(str(path), default_blueprint=blueprint)
    if world:
        log_world(stream, rr, environment, np.asarray(bounds), root="replay/world", options=options)
    stream.log("replay/final_frame", rr.Image(frame), static=True)
    stream.log("replay/stored_frame", rr.Image(stored_frame), static=True)
    if trajectory is not None and len(trajectory):
        # sized from the bounds, as the repertoire's points are
        radius = float(np.max(np.diff(bounds, axis=1))) / 150 if world else 2.0
        stream.log(
            "replay/world/trajectory",
            rr.LineStrips2D([trajectory], radii=radius / 3, colors=[[40, 90, 220]]),
            static=True,
        )
        for t, point in enumerate(trajectory):
            stream.set_time("step", sequence=t)
            stream.log("replay/world/position", rr.Points2D([point], radii=radius))
    flush_recording(stream, path)
    stream.disconnect()


def _spread(points: np.ndarray) -> float:
    return float(np.abs(points).max()) if len(points) else 1.0


class ViewerError(RuntimeError):
    """The viewer could not be started or could not show the recording (one line, for the CLI)."""


def recordings_of(store: Path) -> list[Path]:
    """``store``'s recording files in the order they were written: ``run.rrd``, ``run-2.rrd``,
    ... (numerically, so ``run-10.rrd`` comes after ``run-9.rrd``)."""
    numbered = {}
    for path in store.glob("run*.rrd"):
        match = re.fullmatch(r"run(?:-([0-9]+))?", path.stem)
        if match:
            numbered[path] = int(match[1] or 1)
    return sorted(numbered, key=numbered.get)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _viewer_executable() -> str:
    # the viewer that ships with this environment's rerun-sdk, whatever PATH holds
    import sys

    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ViewerError("no rerun viewer found (it ships with rerun-sdk: pip install rerun-sdk)")
    return found


def show_store(
    store_dir: Path,
    *,
    at: int | None = None,
    screenshot: Path | None = None,
    window: tuple[int, int] = (2400, 1300),
) -> tuple[str, int]:
    """:func:`show` for the run in ``store_dir``, after ``at`` generations (default: all it
    has), with the environment, bounds and run id its store records.

    Returns:
        The viewer's address, the generations shown (the time series') and the generation
        whose snapshot the world panels show (:func:`snapshot_shown`).

    Raises:
        StoreError: not a readable store.
        ValueError: nothing to show (no recording, no generation, ``at`` beyond the store),
            or no directory for the screenshot; nothing has started.
        ViewerError: the viewer did not start or show the recording.
    """
    from taxons.io.store import Store

    if screenshot is not None and not screenshot.parent.is_dir():
        raise ValueError(f"{screenshot}: no such directory {screenshot.parent}")
    with Store.open(store_dir) as store:
        environment = store.identity["environment"]
        bounds = store.bounds
        run_id = store.run_id
        done = len(store.history()["generation"])
        budget = store.job.generations
    if not recordings_of(store_dir):
        raise ValueError(f"{store_dir}: no recording (run*.rrd) to show")
    if done == 0:
        raise ValueError(f"{store_dir}: no generation recorded yet")
    if at is not None and at > done:
        raise ValueError(f"{store_dir}: --at {at}: the store has {done} generations")
    generations = at or done
    address = show(
        store_dir,
        environment=environment,
        bounds=bounds,
        run_id=run_id,
        generation=generations - 1,
        screenshot=screenshot,
        window=window,
        budget=budget,
    )
    return address, generations, snapshot_shown(generations - 1, budget)


def snapshot_shown(generation: int, budget: int, every: int = SNAPSHOT_EVERY) -> int:
    """The generation whose snapshot the world panels show with the cursor at ``generation``
    (0-based) of a run of ``budget`` generations: the latest one logged at or before it
    (every ``every``, and the budget's last)."""
    return generation if generation == budget - 1 else generation - generation % every


def _has_display() -> bool:
    """Whether a window can open here: always on macOS and Windows, with an X or Wayland
    display elsewhere."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def show(
    store: Path,
    *,
    environment: str,
    bounds: np.ndarray | None,
    run_id: str,
    generation: int,
    screenshot: Path | None = None,
    window: tuple[int, int] = (2400, 1300),
    timeout: float = 120.0,
    budget: int | None = None,
) -> str:
    """Opens every recording of ``store`` as one recording in a rerun viewer, laid out by this
    version's blueprint (a recording keeps the blueprint of the version that wrote it), with the
    time cursor paused at ``generation``.

    A recording opened plainly starts at generation 0 and plays, so a first look at a finished
    run shows an almost empty archive; this opens it where the run ended (or anywhere).

    Args:
        store: the run's directory, holding ``run*.rrd``.
        environment, bounds: the run's environment and its ground truth's bounds, None or NaN
            where it has none (the blueprint's views are fitted to them).
        run_id: the store's run id, which is the recording id of every one of its files.
        generation: where the time cursor stops (0-based, as the timeline counts).
        screenshot: if given, a headless viewer draws the window and writes this PNG, then
            quits; otherwise a viewer window opens and outlives this call.
        window: the window's size in logical points.
        timeout: seconds to wait for the recordings to load up to ``generation``.
        budget: the run's generations: the time series panels span 0 to it (None: their data).

    Returns:
        The viewer's address (``rerun+http://127.0.0.1:PORT/proxy``).

    Raises:
        ViewerError: no recording, no viewer, a viewer that cannot draw here (no graphics
            adapter), or recordings that do not reach ``generation`` within ``timeout``.
    """
    import time

    files = recordings_of(store)
    if not files:
        raise ViewerError(f"{store}: no recording (run*.rrd) to show")
    if screenshot is None and not _has_display():
        # the viewer's own failure here is "transport error", which names no cause
        raise ViewerError(
            "no display to open the viewer's window on (DISPLAY and WAYLAND_DISPLAY are "
            f"unset): 'taxons view {store} --screenshot FILE.png' draws it headless, or copy "
            f"{store}/run*.rrd to a machine with a display and open them with 'rerun'"
        )
    rr = import_rerun()
    executable = _viewer_executable()
    port = _free_port()
    width, height = window
    try:
        with quiet_output():  # the viewer's own log lines go where its output goes
            viewer = rr.Viewer.spawn(
                headless=screenshot is not None,
                port=port,
                hide_welcome_screen=True,
                detach_process=screenshot is None,
                executable_path=executable,
                extra_args=["--window-size", f"{width}x{height}"],
            )
    except (RuntimeError, OSError) as exc:
        raise ViewerError(f"the rerun viewer did not start: {str(exc).splitlines()[0]}") from None
    try:
        try:
            viewer.open([str(f) for f in files])
        except ConnectionError as exc:
            raise ViewerError(f"the rerun viewer did not start: {exc}") from None
        recording = None
        deadline = time.monotonic() + timeout
        # the furthest generation loaded so far, and since when: a recording cut short (a
        # truncated file) stops short of the store, and waiting on would wait the whole timeout
        furthest, since = -1, None
        while recording is None:
            for r in viewer.get_state().recordings:
                if not r.location.endswith(f"recording_id={run_id}"):
                    continue
                since = since if since is not None else time.monotonic()
                ends = [t.end for t in r.timelines if t.name == "generation" and t.end is not None]
                if ends and ends[0] > furthest:
                    furthest, since = ends[0], time.monotonic()
                if ends and ends[0] >= generation:
                    recording = r
            if recording is None:
                now = time.monotonic()
                if since is not None and now - since > STALLED_LOAD:
                    held = f"generations up to {furthest + 1}" if furthest >= 0 else "no generation"
                    at = f"; --at {furthest + 1} shows what they hold" if furthest >= 0 else ""
                    raise ViewerError(
                        f"{store}: its recordings hold {held} of the {generation + 1} asked "
                        f"(a recording cut short?){at}"
                    )
                if now > deadline:
                    raise ViewerError(
                        f"{store}: the recordings did not reach generation {generation} "
                        f"within {timeout:.0f} s"
                    )
                time.sleep(0.25)
        # a file opened in the viewer joins a dataset of its own, whose id stands in for the
        # application id; a blueprint sent under that id is the one the recording takes
        application = recording.location.split("app_id=")[1].split("&")[0]
        units, y_down = ground_truth_axes(environment)
        stream = rr.RecordingStream(application, recording_id=run_id)
        stream.set_sinks(rr.GrpcSink(viewer.url))
        blueprint = _blueprint(_known_bounds(bounds), y_down, budget, units)
        stream.send_blueprint(blueprint, make_active=True, make_default=True)
        stream.flush()
        stream.disconnect()
        viewer.set_location(recording.location)
        viewer.set_time("generation", sequence=generation, play_state="paused")
        if screenshot is not None:
            _settled_screenshot(viewer, Path(screenshot).resolve(), deadline)
        return viewer.url
    except TimeoutError as exc:
        raise ViewerError(
            f"{store}: the rerun viewer did not answer within {timeout:.0f} s ({exc}); on a "
            "busy machine, try again"
        ) from None
    finally:
        if screenshot is not None:
            viewer.quit()


def _settled_screenshot(viewer, path: Path, deadline: float) -> None:
    """Screenshots until two in a row are the same picture: the viewer draws what it has
    loaded, and a view's data can arrive a few frames after the cursor moved."""
    import time

    from PIL import Image

    previous = None
    while True:
        try:
            viewer.save_screenshot(str(path))
        except TimeoutError:
            # a viewer on a loaded machine misses the call's own deadline: ask again, within
            # this one
            if time.monotonic() > deadline:
                raise
            continue
        with Image.open(path) as image:
            pixels = np.asarray(image.convert("RGB"))
        if previous is not None and np.array_equal(pixels, previous):
            return
        if time.monotonic() > deadline:
            return
        previous = pixels
        time.sleep(1.0)
