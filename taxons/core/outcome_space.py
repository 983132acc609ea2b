"""How well a learned outcome space carries the ground truth: diagnostics of an archive.

Novelty search needs one thing of its descriptors: that what is far apart in the outcome
space is far apart in the world, and what is near is near. These measures compare the
archive's outcome descriptors with its ground-truth positions (which the search never sees;
they are for judging the space, as coverage is):

- :func:`code_spread`: each code dimension's standard deviation across the archive. A
  collapsed code (every frame mapped to almost the same point, as with a saturated SELU code
  layer) shows as spreads near zero, however diverse a PCA of it may look. A partly
  collapsed one keeps a few live dimensions, which the minimum and median hide, so
  :func:`summarise` also gives the maximum and the count of live dimensions.
- :func:`distance_rank_correlation`: Spearman's rank correlation between code distances and
  position distances over random pairs of archived outcomes.
- :func:`neighbour_agreement`: for each archived outcome, the fraction of its k nearest
  neighbours in code space that are also among its k nearest in position space; novelty is a
  mean distance to the k nearest, so this is the local agreement it relies on.
- :func:`within_cell_share`: the share of the code's variance that lies between outcomes of one
  coverage cell. Coverage counts a cell once, so a code that spends its spread there (the kuka's
  cube turned on the table's edge, say) rewards novelty that coverage does not see.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

__all__ = [
    "code_spread",
    "distance_rank_correlation",
    "neighbour_agreement",
    "summarise",
    "within_cell_share",
]


def code_spread(latents: np.ndarray) -> np.ndarray:
    """Standard deviation of each code dimension across the archive, shape (latent,)."""
    return np.asarray(latents, dtype=np.float64).std(axis=0)


def distance_rank_correlation(
    latents: np.ndarray, positions: np.ndarray, *, rng: np.random.Generator, pairs: int = 5000
) -> float:
    """Spearman's rho between code and position distances over ``pairs`` random pairs."""
    latents = np.asarray(latents, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    i = rng.integers(0, len(latents), pairs)
    j = rng.integers(0, len(latents), pairs)
    keep = i != j
    dz = np.linalg.norm(latents[i[keep]] - latents[j[keep]], axis=1)
    dp = np.linalg.norm(positions[i[keep]] - positions[j[keep]], axis=1)
    return float(spearmanr(dz, dp).statistic)


def neighbour_agreement(latents: np.ndarray, positions: np.ndarray, *, k: int = 15) -> float:
    """Mean fraction of each point's k code-space neighbours that are position neighbours.

    A random code gives about k / N; a code that preserves neighbourhoods gives 1.
    """
    latents = np.asarray(latents, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    k = min(k, len(latents) - 1)
    _, near_code = cKDTree(latents).query(latents, k + 1)
    _, near_world = cKDTree(positions).query(positions, k + 1)
    shared = [len(set(a[1:]) & set(b[1:])) for a, b in zip(near_code, near_world, strict=True)]
    return float(np.mean(shared) / k)


def within_cell_share(latents: np.ndarray, cells: np.ndarray) -> float:
    """The within-cell sum of squares of the codes over their total sum of squares, in [0, 1].

    ``cells`` is each outcome's cell, (N, 2) ints as
    :func:`taxons.core.coverage.coverage_cells` gives them. 0 when the code is a function of
    the cell, about 1 when the cells tell nothing of the code; NaN for fewer than two outcomes
    or a code that does not vary.
    """
    latents = np.asarray(latents, dtype=np.float64)
    if len(latents) < 2:
        return float("nan")
    cells = np.asarray(cells).reshape(len(latents), -1)
    total = ((latents - latents.mean(axis=0)) ** 2).sum()
    if total == 0:
        return float("nan")
    _, group = np.unique(cells, axis=0, return_inverse=True)
    group = group.reshape(-1)
    counts = np.bincount(group)
    means = np.stack([np.bincount(group, weights=z) for z in latents.T], axis=1) / counts[:, None]
    return float(((latents - means[group]) ** 2).sum() / total)


def summarise(
    latents: np.ndarray,
    positions: np.ndarray,
    *,
    seed: int = 0,
    k: int = 15,
    live_spread: float = 0.01,
    cells: np.ndarray | None = None,
    grid: int = 50,
) -> dict[str, float]:
    """The measures in one dict.

    The spread comes as its minimum, median and maximum over dimensions, and as
    ``live_dimensions``, how many spread above ``live_spread``: the paper's saturated SELU
    code spreads under 0.0063 in every dimension at 100 generations, while its two live
    dimensions of a full-budget ant run spread 0.14 and 0.53 with a median of 0.

    Given ``cells`` (each outcome's coverage cell on a ``grid`` x ``grid`` lattice), it also
    gives :func:`within_cell_share` over the archive (``within_cell_share``), the share of
    outcomes in the grid's outer ring of cells (``edge_share``: where an environment whose
    episode ends at its bounds piles them up), and the within-cell share among those and
    among the others (``within_cell_share_edge``, ``within_cell_share_inside``).
    """
    spread = code_spread(latents)
    out = {
        "spread_min": float(spread.min()),
        "spread_median": float(np.median(spread)),
        "spread_max": float(spread.max()),
        "live_dimensions": int((spread > live_spread).sum()),
        "rank_correlation": distance_rank_correlation(
            latents, positions, rng=np.random.default_rng(seed)
        ),
        "neighbour_agreement": neighbour_agreement(latents, positions, k=k),
    }
    if cells is not None:
        latents = np.asarray(latents, dtype=np.float64)
        cells = np.asarray(cells)
        edge = ((cells == 0) | (cells == grid - 1)).any(axis=1)
        out["within_cell_share"] = within_cell_share(latents, cells)
        out["edge_share"] = float(edge.mean())
        out["within_cell_share_edge"] = within_cell_share(latents[edge], cells[edge])
        out["within_cell_share_inside"] = within_cell_share(latents[~edge], cells[~edge])
    return out
