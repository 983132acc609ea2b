import numpy as np
import pytest

from taxons.core.coverage import coverage, coverage_grid

BOUNDS = np.array([[0.0, 600.0], [0.0, 600.0]])


def test_empty_and_single():
    assert coverage(np.zeros((0, 2)), BOUNDS) == 0.0
    assert coverage(np.array([[1.0, 1.0]]), BOUNDS) == pytest.approx(100 / 2500)


def test_points_in_one_cell_count_once():
    points = np.array([[0.5, 0.5], [11.9, 11.9], [6.0, 3.0]])  # cells are 12 units wide
    assert coverage(points, BOUNDS) == pytest.approx(100 / 2500)
    assert coverage(np.array([[11.9, 0.0], [12.0, 0.0]]), BOUNDS) == pytest.approx(200 / 2500)


def test_edges_and_full_coverage():
    centres = (np.arange(50) + 0.5) * 12
    xs, ys = np.meshgrid(centres, centres)
    points = np.c_[xs.ravel(), ys.ravel()]
    assert coverage(points, BOUNDS) == 100.0
    grid = coverage_grid(np.array([[600.0, 600.0], [0.0, 0.0], [-3.0, 700.0]]), BOUNDS)
    assert grid[49, 49] == 1 and grid[0, 0] == 1 and grid[0, 49] == 1 and grid.sum() == 3


def test_grid_is_indexed_x_then_y_over_other_bounds():
    bounds = np.array([[-3.5, 3.5], [-3.5, 3.5]])
    grid = coverage_grid(np.array([[3.4, -3.4]]), bounds, grid=7)
    assert grid[6, 0] == 1 and grid.sum() == 1
