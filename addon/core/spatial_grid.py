"""Uniform spatial grids over flat arrays: boxes or points binned into cubic cells, CSR lists.

A grid covers the axis-aligned box ``lo .. lo + dims * cell`` with ``dims[0] * dims[1] * dims[2]``
cubic cells of edge ``cell``. Cell ``(ix, iy, iz)`` has the flat id ``(ix * dims[1] + iy) * dims[2]
+ iz``. The items of cell ``c`` are ``cell_items[cell_start[c]:cell_start[c + 1]]`` (compressed
sparse rows, as ``offsets``/``neighbors`` elsewhere in the core): item ids are row numbers of the
caller's arrays (triangles, points), so a grid holds no geometry of its own except in
:class:`TriangleGrid`, which keeps each triangle pre-split for the ray and distance kernels.

Users: the scanner simulator's ray casting (:func:`addon.core.scanner.cast_rays`), point-to-mesh
distances (:mod:`addon.core.distance`), and nearest-neighbour searches over points
(:func:`build_point_grid`, :func:`cells_of`): a query looks in its own cell and then in growing
shells of cells; shell ``r`` is at least ``(r - 1) * cell`` away, which bounds the search.

Everything here is array in, array out; the only loop is the count-then-fill binning kernel
(numba, sequential). References: Amanatides & Woo 1987 (the 3D-DDA that walks these cells),
Ericson, *Real-Time Collision Detection* 2005, ch. 7 (uniform grids).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

MAX_CELLS_PER_AXIS = 1024


@dataclass
class UniformGrid:
    """Item ids binned into the cells of a uniform grid.

    Attributes
    ----------
    lo : (3,) float64
        Grid minimum corner.
    cell : float
        Cell edge length (the same on every axis).
    dims : (3,) int64
        Cells per axis.
    cell_start : (cells + 1,) int64, cell_items : (k,) int32
        CSR lists of item ids per cell; cell id ``(ix * dims[1] + iy) * dims[2] + iz``.
    """

    lo: np.ndarray
    cell: float
    dims: np.ndarray
    cell_start: np.ndarray
    cell_items: np.ndarray

    def items_in(self, cell_id: int) -> np.ndarray:
        """(j,) int32 ids of the items binned in the flat cell ``cell_id``."""
        return self.cell_items[self.cell_start[cell_id]:self.cell_start[cell_id + 1]]


@dataclass
class TriangleGrid(UniformGrid):
    """A :class:`UniformGrid` of triangle bounding boxes, the triangles pre-split for the kernels.

    Attributes
    ----------
    v0, e1, e2 : (m, 3) float64
        First corner of each triangle and its two edges from that corner.
    lo, cell, dims, cell_start, cell_items
        As :class:`UniformGrid`; the items are triangle ids (rows of ``v0``).
    """

    v0: np.ndarray = None
    e1: np.ndarray = None
    e2: np.ndarray = None


def cells_of(points, lo, cell: float, dims) -> np.ndarray:
    """Integer cell coordinates of points, clamped into the grid.

    Parameters
    ----------
    points : (q, 3) float
    lo : (3,) float, cell : float, dims : (3,) int
        The grid (a :class:`UniformGrid`'s fields).

    Returns
    -------
    (q, 3) int64
        ``(ix, iy, iz)`` per point; points outside the box get the nearest border cell.
        The flat id is ``(ix * dims[1] + iy) * dims[2] + iz``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dims = np.asarray(dims, dtype=np.int64)
    return np.clip(np.floor((points - np.asarray(lo, np.float64)) / cell).astype(np.int64),
                   0, dims - 1)


def flat_cell_ids(cells, dims) -> np.ndarray:
    """(q,) int64 flat ids of (q, 3) integer cell coordinates in a grid of ``dims`` (3,) cells."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    return (cells[:, 0] * int(dims[1]) + cells[:, 1]) * int(dims[2]) + cells[:, 2]


def bin_boxes(box_min, box_max, lo, cell: float, dims) -> tuple[np.ndarray, np.ndarray]:
    """Bin axis-aligned boxes into every cell they overlap.

    Parameters
    ----------
    box_min, box_max : (m, 3) float
        Box corners (``box_min <= box_max``); boxes outside the grid are clamped onto its border.
    lo : (3,) float, cell : float, dims : (3,) int
        The grid.

    Returns
    -------
    cell_start : (cells + 1,) int64, cell_items : (k,) int32
        CSR lists; each cell's box ids are in increasing order.
    """
    c0 = cells_of(box_min, lo, cell, dims)
    c1 = cells_of(box_max, lo, cell, dims)
    return _bin_boxes(c0, c1, np.asarray(dims, dtype=np.int64))


def build_grid(positions, triangles, cells_per_triangle: float = 2.0) -> TriangleGrid:
    """Bin triangles into a uniform grid by bounding box.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int, m >= 1
    cells_per_triangle : float
        Grid size as a multiple of the triangle count (2 suits a hollow room of small triangles),
        at most :data:`MAX_CELLS_PER_AXIS` cells an axis.

    Returns
    -------
    TriangleGrid
        The box is the triangles' bounding box padded by 1e-6 of its largest extent.
    """
    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        raise ValueError("cannot build a ray-casting grid over zero triangles")
    corners = positions[triangles]                                # (m, 3, 3)
    tmin, tmax = corners.min(1), corners.max(1)
    extent = positions[triangles.ravel()].max(0) - positions[triangles.ravel()].min(0)
    pad = 1e-6 * max(float(extent.max()), 1.0)
    lo = tmin.min(0) - pad
    hi = tmax.max(0) + pad
    size = hi - lo
    volume = float(np.prod(np.maximum(size, 1e-9 * size.max())))
    cell = (volume / (cells_per_triangle * len(triangles))) ** (1 / 3)
    cell = max(cell, float(size.max()) / MAX_CELLS_PER_AXIS)
    dims = np.maximum(np.ceil(size / cell).astype(np.int64), 1)
    # Truncation, not floor: tmin - lo >= 0 here, and this is the binning the kernels expect.
    c0 = np.clip(((tmin - lo) / cell).astype(np.int64), 0, dims - 1)
    c1 = np.clip(((tmax - lo) / cell).astype(np.int64), 0, dims - 1)
    cell_start, cell_items = _bin_boxes(c0, c1, dims)
    v0 = np.ascontiguousarray(corners[:, 0])
    return TriangleGrid(lo, float(cell), dims, cell_start, cell_items, v0,
                        np.ascontiguousarray(corners[:, 1] - v0),
                        np.ascontiguousarray(corners[:, 2] - v0))


def build_point_grid(points, cell: float) -> UniformGrid:
    """Bin points into a uniform grid of cubic cells of edge ``cell``.

    Parameters
    ----------
    points : (n, 3) float, n >= 1, finite
    cell : float > 0
        Cell edge; raised so that no axis has more than :data:`MAX_CELLS_PER_AXIS` cells. A
        radius search of radius ``r <= grid.cell`` needs only the 27 cells around a query.

    Returns
    -------
    UniformGrid
        Items are point ids (rows of ``points``), in increasing order inside each cell. The box
        starts at the points' minimum.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise ValueError("cannot build a point grid over zero points")
    if not np.isfinite(points).all():
        raise ValueError("points contain NaN or inf")
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"grid cell must be a positive finite length, got {cell!r}")
    lo = points.min(0)
    size = points.max(0) - lo
    cell = max(float(cell), float(size.max()) / MAX_CELLS_PER_AXIS)
    dims = np.maximum(np.floor(size / cell).astype(np.int64) + 1, 1)
    ids = flat_cell_ids(cells_of(points, lo, cell, dims), dims)
    order = np.argsort(ids, kind="stable").astype(np.int32)
    counts = np.bincount(ids, minlength=int(np.prod(dims)))
    cell_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return UniformGrid(lo, cell, dims, cell_start, order)


@njit(cache=True)
def _bin_boxes(c0, c1, dims):
    """Count-then-fill CSR binning of integer boxes [c0, c1] (inclusive) into cells."""
    n_cells = int(np.prod(dims))
    counts = np.zeros(n_cells + 1, np.int64)
    for t in range(len(c0)):
        for ix in range(c0[t, 0], c1[t, 0] + 1):
            for iy in range(c0[t, 1], c1[t, 1] + 1):
                for iz in range(c0[t, 2], c1[t, 2] + 1):
                    counts[(ix * dims[1] + iy) * dims[2] + iz + 1] += 1
    cell_start = np.cumsum(counts)
    fill = cell_start[:-1].copy()
    items = np.empty(cell_start[-1], np.int32)
    for t in range(len(c0)):
        for ix in range(c0[t, 0], c1[t, 0] + 1):
            for iy in range(c0[t, 1], c1[t, 1] + 1):
                for iz in range(c0[t, 2], c1[t, 2] + 1):
                    c = (ix * dims[1] + iy) * dims[2] + iz
                    items[fill[c]] = t
                    fill[c] += 1
    return cell_start, items
