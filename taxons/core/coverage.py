"""Coverage of the ground-truth outcome space: the paper's evaluation metric.

The bounds are divided into a grid x grid lattice of equal cells; coverage is the percentage of
cells holding at least one archived outcome. Positions on or beyond a bound fall into the edge
cell, so a robot pressed against the outer wall still counts.
"""

from __future__ import annotations

import numpy as np

__all__ = ["coverage", "coverage_cells", "coverage_grid", "uniformity"]


def coverage_cells(positions: np.ndarray, bounds: np.ndarray, grid: int = 50) -> np.ndarray:
    """The cell (x cell, y cell) of each outcome, int64 (N, 2): the binning that
    :func:`coverage_grid` counts, for asking which outcomes share a cell."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    bounds = np.asarray(bounds, dtype=np.float64)
    lo, hi = bounds[:, 0], bounds[:, 1]
    cells = np.floor((positions - lo) / (hi - lo) * grid).astype(np.int64)
    return np.clip(cells, 0, grid - 1)


def coverage_grid(
    positions: np.ndarray, bounds: np.ndarray, grid: int = 50, *, weights: np.ndarray | None = None
) -> np.ndarray:
    """Counts of outcomes per cell, int64 (grid, grid), indexed [x cell, y cell].

    Args:
        positions: (N, 2) ground-truth (x, y) outcomes.
        bounds: ((x_min, x_max), (y_min, y_max)).
        grid: cells along each axis.
        weights: (N,) values summed per cell instead of counts (float64 then), binned
            exactly as the counts are.
    """
    cells = coverage_cells(positions, bounds, grid)
    if weights is not None:
        sums = np.zeros((grid, grid), dtype=np.float64)
        np.add.at(sums, (cells[:, 0], cells[:, 1]), np.asarray(weights, dtype=np.float64))
        return sums
    counts = np.zeros((grid, grid), dtype=np.int64)
    np.add.at(counts, (cells[:, 0], cells[:, 1]), 1)
    return counts


def coverage(positions: np.ndarray, bounds: np.ndarray | None, grid: int = 50) -> float:
    """Percentage (0 to 100) of the grid's cells that hold at least one of ``positions``.

    NaN when ``bounds`` is None or NaN: the environment has no ground truth to measure.
    """
    if bounds is None or np.isnan(np.asarray(bounds, dtype=np.float64)).any():
        return float("nan")
    counts = coverage_grid(positions, bounds, grid)
    return 100.0 * np.count_nonzero(counts) / counts.size


def uniformity(positions: np.ndarray, bounds: np.ndarray | None, grid: int = 50) -> float:
    """How evenly ``positions`` spread over the grid: 1 minus the Jensen-Shannon distance
    (base 2, so in [0, 1]) between their distribution over the cells and the uniform one.

    1 means every cell holds the same number of outcomes; a repertoire piled in one cell scores
    near 0. NaN without ground truth or without positions.
    """
    if bounds is None or np.isnan(np.asarray(bounds, dtype=np.float64)).any() or not len(positions):
        return float("nan")
    from scipy.spatial.distance import jensenshannon

    counts = coverage_grid(positions, bounds, grid).ravel().astype(np.float64)
    return float(1.0 - jensenshannon(counts, np.ones_like(counts), base=2))
