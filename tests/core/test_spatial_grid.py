"""Uniform grids: every box or point lands in exactly the cells it overlaps, CSR lists are sound."""

import numpy as np
import pytest

from addon.core.spatial_grid import (bin_boxes, build_grid, build_point_grid, cells_of,
                                     flat_cell_ids)


def test_point_grid_bins_every_point_in_its_cell():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(2000, 3))
    grid = build_point_grid(points, 0.25)
    assert grid.cell_start[0] == 0 and grid.cell_start[-1] == len(points)
    assert sorted(grid.cell_items.tolist()) == list(range(len(points)))
    ids = flat_cell_ids(cells_of(points, grid.lo, grid.cell, grid.dims), grid.dims)
    for c in np.unique(ids)[:50]:
        np.testing.assert_array_equal(grid.items_in(c), np.flatnonzero(ids == c))
    # a point's own cell really contains it
    low = grid.lo + cells_of(points, grid.lo, grid.cell, grid.dims) * grid.cell
    assert ((points >= low - 1e-12) & (points <= low + grid.cell + 1e-12)).all()


def test_point_grid_caps_cells_and_rejects_bad_input():
    grid = build_point_grid([[0, 0, 0], [1000.0, 0, 0]], 1e-6)
    assert grid.dims.max() <= 1024 + 1
    with pytest.raises(ValueError, match="zero points"):
        build_point_grid(np.empty((0, 3)), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        build_point_grid([[np.nan, 0, 0]], 1.0)
    with pytest.raises(ValueError, match="positive"):
        build_point_grid([[0, 0, 0]], 0.0)


def test_boxes_land_in_every_overlapped_cell():
    lo, cell, dims = np.zeros(3), 1.0, np.array([4, 3, 2])
    box_min = np.array([[0.5, 0.5, 0.5], [1.5, 0.2, 0.1], [-5.0, -5.0, -5.0]])
    box_max = np.array([[0.6, 0.6, 0.6], [3.5, 2.5, 0.2], [-4.0, -4.0, -4.0]])
    start, items = bin_boxes(box_min, box_max, lo, cell, dims)
    assert start[-1] == 1 + 3 * 3 + 1           # box 1 spans x 1..3, y 0..2, z 0; box 2 clamps
    cells = [set(items[start[c]:start[c + 1]].tolist()) for c in range(int(np.prod(dims)))]
    assert cells[0] == {0, 2}
    assert {c for c, s in enumerate(cells) if 1 in s} == {
        int(flat_cell_ids([[x, y, 0]], dims)[0]) for x in (1, 2, 3) for y in (0, 1, 2)}


def test_triangle_grid_keeps_split_triangles():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    triangles = np.array([[0, 1, 2], [0, 1, 3]])
    grid = build_grid(positions, triangles)
    np.testing.assert_array_equal(grid.v0, positions[[0, 0]])
    np.testing.assert_array_equal(grid.e1, [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(grid.e2, [[0, 1, 0], [0, 0, 1]])
    assert set(grid.cell_items.tolist()) == {0, 1}
