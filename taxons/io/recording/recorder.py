"""The recorder: a run's generations logged to its rerun recording as it runs."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage_grid
from taxons.core.records import Archive, GenerationReport
from taxons.envs.extras import ground_truth_axes, start_position
from taxons.io.recording.blueprint import blueprint, known_bounds
from taxons.io.recording.files import (
    APPLICATION_ID,
    flush_recording,
    import_rerun,
    recording_path,
)
from taxons.io.recording.world import direction_colours, log_world, relative_spread

__all__ = [
    "FRAMES_SHOWN",
    "SNAPSHOT_EVERY",
    "Recorder",
    "is_snapshot",
    "snapshot_shown",
    "world_panels_note",
]

FRAMES_SHOWN = 4
#: generations between two snapshots of the world panels (:class:`Recorder`'s default)
SNAPSHOT_EVERY = 10


def is_snapshot(generation: int, budget: int | None, every: int = SNAPSHOT_EVERY) -> bool:
    """Whether the world panels are logged at ``generation`` (0-based) of a run of ``budget``
    generations: every ``every``, and at the budget's last."""
    return generation % every == 0 or (budget is not None and generation + 1 >= budget)


def world_panels_note(shown: int, every: int = SNAPSHOT_EVERY) -> str:
    """What the world panels show, in the words of the recording's note and of ``taxons
    view``'s: the generation of their snapshot, and how often one is logged."""
    return (
        f"the repertoire, the outcome space, the code spread, the frames and the coverage grid "
        f"show generation {shown} (#{shown}): they are logged every {every} generations and at "
        "the last"
    )


def snapshot_shown(generation: int, budget: int, every: int = SNAPSHOT_EVERY) -> int:
    """The generation whose snapshot the world panels show with the cursor at ``generation``:
    the latest one logged at or before it (:func:`is_snapshot`)."""
    return next(g for g in range(generation, -1, -1) if is_snapshot(g, budget, every))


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
        self.rr = rr = import_rerun()
        self.reconstruct = reconstruct
        self.trained = trained
        self.last_loss = float("nan")
        self.path = recording_path(store)
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.UUID(run_id))
        sinks = [rr.FileSink(str(self.path))]
        if viewer == "spawn":
            self.stream.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        elif viewer is not None:
            sinks.append(rr.GrpcSink(viewer))
        self.bounds = known_bounds(bounds)
        units, y_down = ground_truth_axes(environment)
        self.stream.set_sinks(
            *sinks, default_blueprint=blueprint(self.bounds, y_down, generations, units)
        )
        self.grid = grid
        self.every = every
        self.generations = generations
        start = start_position(environment)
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
            self._log_world(environment, options, start, span)
        self._log_series_styles()
        # logged with each snapshot (not static, which would hide the snapshot's line): the
        # world panels are logged every `every` generations, and a cursor between two shows
        # the earlier one; the note says which
        self.note = _run_note(method, reconstruct)
        self.method = method

    def _log_world(self, environment: str, options: dict | None, start, span: float) -> None:
        """The static world: the map and axes, the start, and the coverage grid's placing."""
        rr = self.rr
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
                translation=[x0, y0, 0],
                scale=[(x1 - x0) / self.grid, (y1 - y0) / self.grid, 1],
            ),
            static=True,
        )

    def _log_series_styles(self) -> None:
        rr = self.rr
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

    def log(self, report: GenerationReport, archive: Archive, *, last: bool = False) -> None:
        """Logs generation ``report.generation``, whose repertoire is ``archive``; its world
        panels too where it is a snapshot (:func:`is_snapshot`, or ``last``)."""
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
        if last or is_snapshot(report.generation, self.generations, self.every):
            self._log_archive(archive, report)

    def _log_archive(self, archive: Archive, report: GenerationReport) -> None:
        rr, log = self.rr, self.stream.log
        positions = archive.positions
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
        words = world_panels_note(report.generation, self.every)
        snapshot = words[0].upper() + words[1:] + "."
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


def _spread(points: np.ndarray) -> float:
    return float(np.abs(points).max()) if len(points) else 1.0
