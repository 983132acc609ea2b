import numpy as np

from taxons.core.outcome_space import (
    code_spread,
    distance_rank_correlation,
    neighbour_agreement,
    summarise,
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
