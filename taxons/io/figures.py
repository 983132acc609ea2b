"""Every figure taxons draws: report plots, coverage heatmaps, frames as PNG files.

Built on :func:`taxons.core.coverage.coverage_grid`, so a heatmap bins positions exactly as the
coverage metric counts them, and on the environments' declared extras
(:func:`taxons.envs.extras.ground_truth_axes`,
:func:`~taxons.envs.extras.obstacle_map`), so that a plot is drawn the way the
environment's frames show it. matplotlib is imported when a figure is drawn, with its
non-interactive back end.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage_grid
from taxons.envs.environment import FRAME_SHAPE
from taxons.envs.extras import ground_truth_axes, obstacle_map, start_position

__all__ = [
    "METHOD_COLOURS",
    "contact_sheet",
    "coverage_figure",
    "display_name",
    "final_figure",
    "heatmap_figure",
    "method_of",
    "method_styles",
    "save_png",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # an SVG's ids are drawn from a random salt unless one is set: a report made again from
    # its digests then differed in every id
    matplotlib.rcParams["svg.hashsalt"] = "taxons"
    return plt


def _save(fig, path: Path) -> None:
    """``fig`` to ``path`` (its type from the suffix), the same bytes for the same figure:
    without the date an SVG records by default."""
    fig.savefig(path, dpi=120, metadata={"Date": None} if path.suffix == ".svg" else None)


def save_png(path: Path, image: np.ndarray) -> None:
    """Writes a uint8 (H, W, 3) image to ``path``."""
    from PIL import Image

    Image.fromarray(image).save(path)


def contact_sheet(
    frames: np.ndarray, gap: int = 2, *, labels: list[str] | None = None, scale: int = 1
) -> np.ndarray:
    """The frames (N, 64, 64, 3) tiled row by row on a white sheet, ``gap`` pixels apart,
    each enlarged ``scale`` times (nearest pixel) and, with ``labels``, its label written in a
    strip under it."""
    n = len(frames)
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    h, w = FRAME_SHAPE[0] * scale, FRAME_SHAPE[1] * scale
    strip = 11 if labels is not None else 0
    cell_h = h + strip
    sheet = np.full((rows * (cell_h + gap) - gap, cols * (w + gap) - gap, 3), 255, np.uint8)
    for k, frame in enumerate(frames):
        r, c = divmod(k, cols)
        big = np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1)
        sheet[r * (cell_h + gap) : r * (cell_h + gap) + h, c * (w + gap) : c * (w + gap) + w] = big
    if labels is None:
        return sheet
    from PIL import Image, ImageDraw

    image = Image.fromarray(sheet)
    draw = ImageDraw.Draw(image)
    for k, text in enumerate(labels):
        r, c = divmod(k, cols)
        draw.text((c * (w + gap) + 1, r * (cell_h + gap) + h), text, fill=(0, 0, 0))
    return np.asarray(image)


#: One colour per method in every figure (matplotlib's tab10, NT and NS the paper's
#: baselines in grey-blue and green); a label ``job:method`` takes its method's colour.
METHOD_COLOURS = {
    "taxons": "#d62728",
    "taxo-n": "#ff7f0e",
    "taxo-s": "#9467bd",
    "nt": "#1f77b4",
    "ns": "#2ca02c",
    "pns": "#8c564b",
    "rns": "#e377c2",
    "rs": "#7f7f7f",
}
_DISPLAY = {"taxons": "TAXONS", "taxo-n": "TAXO-N", "taxo-s": "TAXO-S"}
_LINESTYLES = ("-", "--", ":", "-.")


def method_of(label: str) -> str:
    """The method of a report label: ``"kuka-norm:taxons"`` -> ``"taxons"``."""
    return label.rsplit(":", 1)[-1]


def display_name(label: str) -> str:
    """How a figure names a method: ``"taxons"`` -> ``"TAXONS"``, ``"kuka-norm:taxons"`` ->
    ``"TAXONS (kuka-norm)"``."""
    job, _, method = label.rpartition(":")
    name = _DISPLAY.get(method, method.upper())
    return f"{name} ({job})" if job else name


def method_styles(methods) -> dict[str, tuple[str, str]]:
    """(colour, line style) per label: the method's colour, and a new line style for each
    further label of the same method (two jobs' TAXONS in one comparison)."""
    seen: dict[str, int] = {}
    styles = {}
    for label in methods:
        method = method_of(label)
        k = seen.get(method, 0)
        seen[method] = k + 1
        colour = METHOD_COLOURS.get(method, f"C{len(styles) % 10}")
        styles[label] = (colour, _LINESTYLES[k % len(_LINESTYLES)])
    return styles


def coverage_figure(
    out: Path, group: str, methods, by_method, *, paper_budget=None, counted: int | None = None
) -> None:
    """``out/<group>-coverage.{png,svg}``: each method's mean coverage over its seeds against
    the repertoire's size, with one standard deviation around it; each method drawn as far
    as its shortest seed. Where some methods go on past ``counted`` (the generation the
    report's tables count at), a dotted line marks it and the title names both."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = method_styles(methods)
    generations = 0
    for m in methods:
        runs = by_method[m]
        n = min(r.generations for r in runs)
        generations = max(generations, n)
        curves = np.stack([r.coverage[:n] for r in runs])
        x = runs[0].archive_size[:n]
        mean = curves.mean(axis=0)
        colour, style = styles[m]
        ax.plot(x, mean, color=colour, linestyle=style, label=f"{display_name(m)} ({len(runs)})")
        if len(runs) > 1:
            std = curves.std(axis=0, ddof=1)
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.15)
    ax.set_xlabel("policies in the repertoire")
    ax.set_ylabel("coverage (%)")
    budget = f" (the paper's: {paper_budget})" if paper_budget else ""
    span = f"{generations} generations"
    if counted is not None and counted < generations:
        # runs of several budgets: the curves run on, the tables stop at the shortest
        at = int(by_method[methods[0]][0].archive_size[counted - 1])
        ax.axvline(at, color="0.3", linestyle=":", linewidth=1)
        span = f"up to {generations} generations; the tables count at {counted} (dotted)"
    ax.set_title(f"{group}: coverage over {span}{budget}", fontsize=10)
    ax.text(
        0.99,
        0.02,
        "mean and one std over seeds (seeds in brackets)",
        transform=ax.transAxes,
        ha="right",
        fontsize=7,
        color="0.4",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    for ext in ("png", "svg"):
        _save(fig, out / f"{group}-coverage.{ext}")
    plt.close(fig)


def final_figure(
    out: Path,
    group: str,
    methods,
    finals,
    *,
    generations: int | None = None,
    paper: dict[str, float] | None = None,
    paper_budget: int | None = None,
) -> None:
    """``out/<group>-final.{png,svg}``: the final coverages per method, a box and the seeds,
    and a marker at the paper's figure for the methods it gives one (``paper``, by method)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = method_styles(methods)
    paper = paper or {}
    data = [[c for c, _ in finals[m]] for m in methods]
    ax.boxplot(
        data,
        # a comparison's "TAXONS (kuka-full-episode)" beside the next overlapped: the job on
        # a line of its own
        tick_labels=[display_name(m).replace(" (", "\n(", 1) for m in methods],
        showfliers=False,
        medianprops={"color": "black"},
    )
    rng = np.random.default_rng(0)  # jitter of the dots only
    for i, (m, values) in enumerate(zip(methods, data, strict=True), start=1):
        x = i + rng.uniform(-0.12, 0.12, len(values))
        ax.scatter(x, values, s=14, alpha=0.8, color=styles[m][0])
    marked = [(i, paper[method_of(m)]) for i, m in enumerate(methods, 1) if method_of(m) in paper]
    if marked and generations and paper_budget and generations < paper_budget:
        # the paper's figures are at its full budget: beside short runs they only squash the
        # boxes, and compare nothing
        ax.text(
            0.99,
            0.02,
            f"the paper's figures, at {paper_budget} generations, are not marked",
            transform=ax.transAxes,
            ha="right",
            fontsize=7,
            color="0.4",
        )
        marked = []
    if marked:
        at = f" at {paper_budget} generations" if paper_budget else ""
        ax.scatter(
            *zip(*marked, strict=True),
            marker="*",
            s=140,
            color="black",
            zorder=3,
            label=f"the paper's figure{at}",
        )
        ax.legend(fontsize=8, loc="best")
    ax.set_ylabel("final coverage (%)")
    after = f" after {generations} generations" if generations else ""
    ax.set_title(f"{group}: final coverage per method{after}", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    for ext in ("png", "svg"):
        _save(fig, out / f"{group}-final.{ext}")
    plt.close(fig)


def heatmap_figure(
    *,
    positions: np.ndarray,
    bounds: np.ndarray,
    grid: int,
    environment: str,
    title: str,
    path: Path,
    values: np.ndarray | None = None,
    label: str = "archived policies per cell",
) -> None:
    """Draws the coverage grid of ``positions`` (or the mean of ``values`` per cell) to
    ``path``, over the environment's obstacles where it declares them (the maze's walls)."""
    plt = _pyplot()
    counts = coverage_grid(positions, bounds, grid).astype(np.float64)
    if values is not None:
        sums = coverage_grid(positions, bounds, grid, weights=values)
        counts = np.divide(sums, counts, out=np.full_like(sums, np.nan), where=counts > 0)
    fig, ax = plt.subplots(figsize=(5, 4.5))
    (x0, x1), (y0, y1) = bounds
    shown = np.where(
        np.isnan(counts) | (counts == 0) if values is None else np.isnan(counts), np.nan, counts
    ).T
    units, y_down = ground_truth_axes(environment or "")
    walls = obstacle_map(environment or "", 200)
    norm = None
    if values is None and np.nanmax(shown, initial=0) > 10:
        from matplotlib.colors import LogNorm

        # a few cells pile up dozens of policies (the start, a corner) where most hold one to
        # a few: on a linear scale every cell but the piles read alike
        norm = LogNorm(vmin=1, vmax=np.nanmax(shown))
    image = ax.imshow(shown, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", norm=norm)
    if walls is not None:
        # over the cells (a goal cell that straddles a wall shows the wall), transparent
        # elsewhere; rows along y from y0: drawn with y0 on top, then the axis is set the way
        # y points
        solid = np.ma.masked_less(walls, 0.5)
        ax.imshow(solid, extent=(x0, x1, y1, y0), cmap="Greys", vmin=0, vmax=1.4, alpha=0.8)
    start = start_position(environment or "")
    if start is not None:
        ax.plot(*start, marker="X", markersize=9, color="white", markeredgecolor="black")
        ax.annotate(
            "start",
            start,
            xytext=(6, 6),
            textcoords="offset points",
            fontsize=8,
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "lw": 0},
        )
    if y_down:
        ax.set_ylim(y1, y0)
        units += ", y down"
    else:
        ax.set_ylim(y0, y1)
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    bar = fig.colorbar(image, ax=ax, label=label)
    if norm is not None:
        # plain counts on the log scale, not 10^0 and 10^1
        ticks = [t for t in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if t <= norm.vmax]
        bar.set_ticks(ticks, labels=[str(t) for t in ticks])
        bar.ax.minorticks_off()
    elif values is None:
        from matplotlib.ticker import MaxNLocator

        bar.locator = MaxNLocator(integer=True)  # counts: no ticks at 1.25
        bar.update_ticks()
    # wrapped: a long job name made the title wider than the figure, cut at its left edge
    # and drawn over by the colour bar
    ax.set_title(textwrap.fill(title, 48), fontsize=9)
    fig.tight_layout()
    _save(fig, Path(path))
    plt.close(fig)
