import numpy as np

from taxons.core.coverage import coverage_cells
from taxons.core.outcome_space import (
    code_spread,
    distance_rank_correlation,
    neighbour_agreement,
    summarise,
    within_cell_share,
)


def positions(n=400, seed=0):
    return np.random.default_rng(seed).uniform(0, 600, (n, 2))


def test_a_faithful_code_scores_high_and_a_random_one_does_not():
    p = positions()
    rotation = np.array([[0.6, -0.8], [0.8, 0.6]])
    faithful = np.c_[p @ rotation * 0.01, np.zeros((len(p), 8))]  # any rigid map, scaled
    noise = np.random.default_rng(1).normal(size=(len(p), 10))
    rng = np.random.default_rng(0)
    assert distance_rank_correlation(faithful, p, rng=rng) > 0.99
    assert neighbour_agreement(faithful, p, k=15) > 0.99
    assert abs(distance_rank_correlation(noise, p, rng=rng)) < 0.1
    # a random code shares about k / N of its neighbours by chance
    assert neighbour_agreement(noise, p, k=15) < 0.1


def test_a_collapsed_code_shows_in_its_spread():
    p = positions()
    collapsed = np.full((len(p), 10), -1.758) + 1e-5 * p[:, :1]
    spread = code_spread(collapsed)
    assert spread.shape == (10,) and spread.max() < 1e-2
    summary = summarise(collapsed, p)
    assert summary["spread_median"] < 1e-2
    assert summary["live_dimensions"] == 0
    assert set(summary) == {
        "spread_min",
        "spread_median",
        "spread_max",
        "live_dimensions",
        "rank_correlation",
        "neighbour_agreement",
    }


def test_live_dimensions_count_what_the_median_hides():
    p = positions()
    # eight dimensions pinned at SELU's floor, two still carrying the position
    code = np.c_[np.full((len(p), 8), -1.758), p * 1e-3]
    summary = summarise(code, p)
    assert summary["spread_median"] < 1e-2
    assert summary["live_dimensions"] == 2
    assert summary["spread_max"] == code_spread(code).max()
    assert summarise(code, p, live_spread=1.0)["live_dimensions"] == 0


def test_within_cell_share_is_zero_for_a_code_of_the_cell_and_near_one_for_noise():
    rng = np.random.default_rng(0)
    cells = np.repeat(np.arange(20), 50)[:, None] * np.array([[1, 0]])
    of_the_cell = np.c_[np.sin(cells[:, 0]), np.cos(cells[:, 0])]
    noise = rng.normal(size=(len(cells), 3))
    assert within_cell_share(of_the_cell, cells) < 1e-12
    # independent of the cell: what stays within is (N - cells) / (N - 1) in expectation
    assert 0.9 < within_cell_share(noise, cells) <= 1.0
    assert np.isnan(within_cell_share(noise[:1], cells[:1]))
    assert np.isnan(within_cell_share(np.ones((10, 2)), cells[:10]))


def test_summarise_splits_the_within_cell_share_at_the_grid_edge():
    rng = np.random.default_rng(1)
    bounds = np.array([[0.0, 1.0], [0.0, 1.0]])
    inside = rng.uniform(0.1, 0.9, (300, 2))
    # outcomes piled against the x bound, their codes varying within the edge cells
    edge = np.c_[np.full(100, 1.0), rng.uniform(0.1, 0.9, 100)]
    p = np.r_[inside, edge]
    cells = coverage_cells(p, bounds, grid=10)
    # the cell, plus a trace of the position, so that no two codes coincide: scipy's k-d tree
    # segfaulted here on many identical points
    code = np.c_[cells.astype(float), 1e-4 * p[:, :1], np.zeros(len(p))]
    code[300:, 2] = rng.normal(scale=5.0, size=100)
    summary = summarise(code, p, cells=cells, grid=10)
    on_edge = ((cells == 0) | (cells == 9)).any(axis=1)
    assert summary["edge_share"] == on_edge.mean()
    # all that varies within an inside cell is the trace: 1e-4 of a 0.1-wide cell
    assert summary["within_cell_share_inside"] < 1e-11
    assert summary["within_cell_share_edge"] > 0.5
    assert 0 < summary["within_cell_share"] < summary["within_cell_share_edge"]
    assert "within_cell_share" not in summarise(code, p)
    # no outcome on the edge (the ant, whose episode ends inside its grid): NaN there, no error
    away = summarise(code[:300], p[:300], cells=cells[:300], grid=10)
    assert away["edge_share"] == on_edge[:300].mean()
    assert np.isnan(away["within_cell_share_edge"]) == (not on_edge[:300].any())
