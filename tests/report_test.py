import numpy as np
import pytest

from taxons.coverage import uniformity
from taxons.report import _smallest_p, holm


def test_holm_step_down():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> made monotone
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    out = holm([0.02, float("nan"), 0.01])
    assert np.isnan(out[1]) and out[0] == pytest.approx(0.02) and out[2] == pytest.approx(0.02)


def test_holm_is_not_sidak():
    p = np.array([0.01, 0.02, 0.03])
    sidak = 1 - (1 - p) ** 3
    assert not np.allclose(holm(p.tolist()), sidak)
    assert holm(p.tolist()) == pytest.approx([0.03, 0.04, 0.04])


def test_uniformity_extremes():
    bounds = np.array([[0.0, 1.0], [0.0, 1.0]])
    centres = (np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) + 0.5) / 10
    assert uniformity(centres, bounds, grid=10) == pytest.approx(1.0)
    piled = np.full((100, 2), 0.55)
    assert uniformity(piled, bounds, grid=10) < 0.1
    half = centres[centres[:, 0] < 0.5]
    assert 0.1 < uniformity(half, bounds, grid=10) < 0.9
    assert np.isnan(uniformity(piled, None))


def test_smallest_mann_whitney_p():
    from scipy.stats import mannwhitneyu

    for n in (2, 3, 5):
        separated = mannwhitneyu(range(n), range(10, 10 + n), alternative="two-sided").pvalue
        assert _smallest_p(n) == pytest.approx(separated)
