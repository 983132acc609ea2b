"""The layout a recording opens in (rerun's blueprint): the time series on one axis from
generation 0 to the budget, the world views fitted to the ground truth's bounds, the outcome
space, the frames and the note."""

from __future__ import annotations

import numpy as np

__all__ = ["axes_words", "blueprint", "known_bounds"]


def known_bounds(bounds) -> np.ndarray | None:
    """The bounds as an array, or None where the environment has no ground truth (None or NaN,
    as a store records it)."""
    return None if bounds is None or np.isnan(bounds).any() else np.asarray(bounds)


def axes_words(units: str, y_down: bool) -> str:
    """How a world view's title names its axes: "x, y in m", "x, y in world units, y down"."""
    return f"x, y in {units}" + (", y down" if y_down else "")


def world_view(layer: str, name: str, bounds: np.ndarray | None, y_down: bool):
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


def time_series_views(generations: int | None) -> list:
    """The progress plots (coverage, archive size, loss) and the selection plots (novelty,
    surprise, the metric chosen), each spanning generation 0 to ``generations`` (their data
    where None)."""
    import rerun.blueprint as rrb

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
    views = [
        rrb.TimeSeriesView(origin=origin, name=title, axis_x=axis)
        for origin, title in (
            ("metrics/coverage", "coverage (%)"),
            ("metrics/archive_size", "archive size"),
            (
                "metrics/ae_loss",
                "autoencoder loss (MSE; x: a jump of over 3x, o: undone by the guard)",
            ),
            ("selection/novelty", "novelty (population mean, max)"),
            ("selection/surprise", "surprise (population mean, max)"),
        )
    ]
    views.append(
        rrb.TimeSeriesView(
            origin="selection/metric",
            name="metric chosen (0 novelty, 1 surprise, 2 random)",
            axis_x=axis,
            axis_y=rrb.ScalarAxis(range=(-0.2, 2.2), zoom_lock=True),
        )
    )
    return views


def blueprint(
    bounds: np.ndarray | None = None,
    y_down: bool = False,
    generations: int | None = None,
    units: str = "world units",
):
    """The whole layout: the time series on the left, the repertoire and the outcome space in
    the middle, the frames, the note and the coverage grid on the right."""
    import rerun.blueprint as rrb

    # the units in the world views' titles: as the arrows' labels they were cut at the view's
    # edge ("(world units)") and hard to read on the arrows' colours
    axes = axes_words(units, y_down)
    repertoire = world_view(
        "repertoire",
        f"repertoire: final positions ({axes}), coloured by direction from the start",
        bounds,
        y_down,
    )
    outcome_space = rrb.Horizontal(
        rrb.Spatial2DView(
            origin="latent/pca", name="outcome space (PCA of the codes), same colours"
        ),
        rrb.BarChartView(
            origin="latent/spread",
            name="code spread: std/(|mean|+std) per dimension, and a bar of 1 (scale)",
        ),
    )
    frames = rrb.Vertical(
        rrb.Spatial2DView(
            origin="frames", name="first 4 of the population: final frames (top), reconstructions"
        ),
        rrb.TextDocumentView(origin="notes", name="about this run"),
        world_view("coverage", f"coverage grid: cells reached ({axes})", bounds, y_down),
        row_shares=[2, 1, 4],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*time_series_views(generations), row_shares=[3, 3, 3, 3, 3, 2]),
            rrb.Vertical(repertoire, outcome_space, row_shares=[3, 2]),
            frames,
            column_shares=[2, 3, 2],
        ),
        collapse_panels=True,
    )
