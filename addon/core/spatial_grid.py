"""Uniform spatial grids over flat arrays: boxes or points binned into cubic cells, CSR lists.

A grid covers the axis-aligned box ``lo .. lo + dims * cell`` with ``dims[0] * dims[1] * dims[2]``
cubic cells of edge ``cell``. Cell ``(ix, iy, iz)`` has the flat id ``(ix * dims[1] + iy) * dims[2]
+ iz``. The items of cell ``c`` are ``cell_items[cell_start[c]:cell_start[c + 1]]`` (compressed
sparse rows, as ``offsets``/``neighbors`` elsewhere in the core): item ids are row numbers of the
caller's arrays (triangles, points), so a grid holds no geometry of its own except in
:class:`TriangleGrid`, which keeps each triangle pre-split for the ray and distance kernels.

Users: the scanner simulator's ray casting (:func:`addon.core.scanner.cast_rays`), point-to-mesh
distances (:mod:`addon.core.distance`), and nearest-neighbour searches over points
(:func:`build_point_index`, :func:`nearest_points`, :func:`estimate_normals`, used by
:mod:`addon.core.register`): a query looks in its own cell and then in growing
shells of cells; shell ``r`` is at least ``(r - 1) * cell`` away, which bounds the search.

Everything here is array in, array out; the only loop is the count-then-fill binning kernel
(numba, sequential). References: Amanatides & Woo 1987 (the 3D-DDA that walks these cells),
Ericson, *Real-Time Collision Detection* 2005, ch. 7 (uniform grids).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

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
    # elementwise over the three corners, not a reduction along the short middle axis, and the
    # extent from the boxes rather than two more gathers of every corner (same values: min and
    # max are exact; at 4 M points the zipper's build_grid took 22 of its 85 s)
    tmin = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])
    tmax = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    low, high = tmin.min(0), tmax.max(0)
    extent = high - low
    pad = 1e-6 * max(float(extent.max()), 1.0)
    lo = low - pad
    hi = high + pad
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

# --------------------------------------------------------------------------------------------
# Nearest-neighbour searches over a point grid (exact within a radius)


@dataclass
class PointIndex:
    """Points of a :class:`UniformGrid` copied in cell order, ready for the search kernels.

    Attributes
    ----------
    grid : UniformGrid
        The grid; its items are row numbers of the caller's ``points``.
    sorted_points : (n, 3) float64
        ``points[grid.cell_items]``: the points of each cell next to each other in memory, so a
        query walks contiguous rows.
    """

    grid: UniformGrid
    sorted_points: np.ndarray

    @property
    def n_points(self) -> int:
        return int(len(self.sorted_points))


def build_point_index(points, radius: float, max_cells: int | None = None) -> PointIndex:
    """Grid the points for searches of at most ``radius`` (cells at least ``radius`` wide).

    Parameters
    ----------
    points : (n, 3) float, n >= 1
    radius : float > 0
        The largest search radius planned; the cell edge is at least this, so a search looks at
        the 27 cells around the query.
    max_cells : int, optional
        Cap on the dense cell count (default ``max(4 n, 2**20)``): a sparse cloud in a large box
        (a room scanned at 1 cm searches) gets cells wider than ``radius`` rather than gigabytes
        of empty cells.

    Returns
    -------
    PointIndex
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise ValueError("cannot index zero points")
    if not np.isfinite(points).all():
        raise ValueError("points contain NaN or inf")
    size = points.max(0) - points.min(0)
    cap = max(4 * len(points), 2 ** 20) if max_cells is None else int(max_cells)
    volume = float(np.prod(size + radius))
    cell = max(float(radius), (volume / cap) ** (1.0 / 3.0))
    grid = build_point_grid(points, cell)
    return PointIndex(grid, np.ascontiguousarray(points[grid.cell_items]))


def nearest_points(index: PointIndex, queries, max_distance: float):
    """The nearest indexed point of each query, if one lies within ``max_distance``.

    Parameters
    ----------
    index : PointIndex
    queries : (q, 3) float
    max_distance : float > 0
        Searches this far (exactly: cells beyond the grid's cell edge are walked too).

    Returns
    -------
    nearest : (q,) int64
        Row of the caller's ``points`` nearest to each query, or -1 when none is within reach.
    distance : (q,) float64
        Distance to it (``inf`` where ``nearest`` is -1).
    """
    slot, d2 = nearest_slots(index, queries, max_distance)
    found = slot >= 0
    nearest = np.full(len(slot), -1, np.int64)
    nearest[found] = index.grid.cell_items[slot[found]]
    distance = np.full(len(slot), np.inf)
    distance[found] = np.sqrt(d2[found])
    return nearest, distance


def nearest_slots(index: PointIndex, queries, max_distance: float):
    """:func:`nearest_points` in the index's own order, for loops that query it many times.

    Returns
    -------
    slot : (q,) int64
        Row of ``index.sorted_points`` nearest to each query, or -1 when none is within reach.
    d2 : (q,) float64
        Squared distance to it (``inf`` where ``slot`` is -1).
    """
    queries = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 3)
    grid = index.grid
    reach = max(1, int(np.ceil(max_distance / grid.cell)))
    return _nearest_kernel(index.sorted_points, grid.cell_start, np.asarray(grid.lo, np.float64),
                           float(grid.cell), np.asarray(grid.dims, np.int64), queries,
                           float(max_distance) ** 2, reach)


def estimate_normals(index: PointIndex, k: int = 16, radius: float | None = None, viewpoints=None,
                     point_view=None):
    """Unit normals by principal components of each point's ``k`` nearest neighbours.

    Parameters
    ----------
    index : PointIndex
        Built over the points whose normals are wanted.
    k : int >= 3
        Neighbours (the point itself included) fitted by a plane.
    radius : float, optional
        Neighbours farther than this are ignored (default: the grid's cell edge, the farthest
        the 27-cell search can see). Points with fewer than 3 neighbours get a zero normal.
    viewpoints : (s, 3) float, optional
        Scanner positions; with ``point_view`` (n,) int (which viewpoint saw each point) each
        normal is turned to face its scanner, as a range scan's surfaces do.

    Returns
    -------
    normals : (n, 3) float64
        Unit normals in the caller's point order (zero where undetermined).
    curvature : (n,) float64
        Surface variation ``l0 / (l0 + l1 + l2)`` of the neighbourhood (0 flat .. 1/3 isotropic).
    """
    grid = index.grid
    if k < 3:
        raise ValueError(f"normal estimation needs k >= 3 neighbours, got {k}")
    radius = float(grid.cell) if radius is None else float(radius)
    points, order = index.sorted_points, grid.cell_items
    # The kernel opens rings of cells nearest first and stops once k neighbours are certain, so
    # it wants cells of a few times k points. An index built for a wide radius on a dense scan
    # holds hundreds in the cells where most points are (its mean per point, sum c^2 / n, is
    # what a search pays); such a grid is rebuilt finer, as far as the cell cap allows.
    counts = np.diff(grid.cell_start).astype(np.float64)
    crowd = float(counts @ counts) / max(len(points), 1)
    if crowd > 8.0 * k:
        fine = build_point_index(points, grid.cell * max(math.sqrt(2.0 * k / crowd), 0.125))
        if fine.grid.cell < 0.75 * grid.cell:
            points, order, grid = fine.sorted_points, order[fine.grid.cell_items], fine.grid
    reach = max(1, int(np.ceil(radius / grid.cell)))
    normals_sorted, curvature_sorted = _normals_kernel(
        points, grid.cell_start, np.asarray(grid.lo, np.float64), float(grid.cell),
        np.asarray(grid.dims, np.int64), int(k), radius * radius, reach)
    normals = np.empty_like(normals_sorted)
    curvature = np.empty_like(curvature_sorted)
    normals[order] = normals_sorted
    curvature[order] = curvature_sorted
    if viewpoints is not None and point_view is not None:
        points = np.empty_like(index.sorted_points)
        points[index.grid.cell_items] = index.sorted_points
        towards = np.asarray(viewpoints, np.float64)[np.asarray(point_view)] - points
        flip = np.einsum("ij,ij->i", normals, towards) < 0
        normals[flip] *= -1.0
    return normals, curvature


@njit(cache=True)
def _box_d2(x, lo, cell, i):
    """Squared distance along one axis from coordinate x to cell i's slab [lo + i cell, lo + (i+1) cell]."""
    a = lo + i * cell
    if x < a:
        return (a - x) * (a - x)
    b = a + cell
    if x > b:
        return (x - b) * (x - b)
    return 0.0


@njit(cache=True)
def _scan_cell(points, start, stop, x, y, z, best, slot):
    for s in range(start, stop):
        dx = points[s, 0] - x
        dy = points[s, 1] - y
        dz = points[s, 2] - z
        d2 = dx * dx + dy * dy + dz * dz
        if d2 <= best:
            best = d2
            slot = s
    return best, slot


@njit(cache=True, parallel=True)
def _nearest_kernel(points, cell_start, lo, cell, dims, queries, max_d2, reach):
    """Nearest sorted point within sqrt(max_d2) of each query: (slot or -1, squared distance).

    The query's own cell goes first; a neighbour cell is opened only if its box is nearer than
    the best point so far (on a scanned surface the own cell usually settles it).
    """
    n_q = len(queries)
    slots = np.full(n_q, -1, np.int64)
    best_d2 = np.full(n_q, np.inf)
    for q in prange(n_q):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        cx = int(np.floor((x - lo[0]) / cell))
        cy = int(np.floor((y - lo[1]) / cell))
        cz = int(np.floor((z - lo[2]) / cell))
        best = max_d2
        slot = -1
        own = -1
        if 0 <= cx < dims[0] and 0 <= cy < dims[1] and 0 <= cz < dims[2]:
            own = (cx * dims[1] + cy) * dims[2] + cz
            best, slot = _scan_cell(points, cell_start[own], cell_start[own + 1], x, y, z, best, slot)
        for ix in range(max(cx - reach, 0), min(cx + reach, dims[0] - 1) + 1):
            bx = _box_d2(x, lo[0], cell, ix)
            if bx > best:
                continue
            for iy in range(max(cy - reach, 0), min(cy + reach, dims[1] - 1) + 1):
                bxy = bx + _box_d2(y, lo[1], cell, iy)
                if bxy > best:
                    continue
                base = (ix * dims[1] + iy) * dims[2]
                for iz in range(max(cz - reach, 0), min(cz + reach, dims[2] - 1) + 1):
                    c = base + iz
                    if c == own or bxy + _box_d2(z, lo[2], cell, iz) > best:
                        continue
                    best, slot = _scan_cell(points, cell_start[c], cell_start[c + 1], x, y, z, best, slot)
        if slot >= 0:
            slots[q] = slot
            best_d2[q] = best
    return slots, best_d2


@njit(cache=True)
def _smallest_eigenvector(a00, a01, a02, a11, a12, a22):
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3 x 3 matrix, and the values.

    Closed-form eigenvalues (Smith 1961, trigonometric), then the vector as the largest cross
    product of two rows of ``A - l_min I`` (no LAPACK call per point).
    """
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return 0.0, 0.0, 0.0, q, q, q
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    r = min(max(r, -1.0), 1.0)
    phi = np.arccos(r) / 3.0
    l_max = q + 2.0 * p * np.cos(phi)
    l_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    l_mid = 3.0 * q - l_max - l_min
    r0x, r0y, r0z = a00 - l_min, a01, a02
    r1x, r1y, r1z = a01, a11 - l_min, a12
    r2x, r2y, r2z = a02, a12, a22 - l_min
    c0x, c0y, c0z = r0y * r1z - r0z * r1y, r0z * r1x - r0x * r1z, r0x * r1y - r0y * r1x
    c1x, c1y, c1z = r0y * r2z - r0z * r2y, r0z * r2x - r0x * r2z, r0x * r2y - r0y * r2x
    c2x, c2y, c2z = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
    n0 = c0x * c0x + c0y * c0y + c0z * c0z
    n1 = c1x * c1x + c1y * c1y + c1z * c1z
    n2 = c2x * c2x + c2y * c2y + c2z * c2z
    if n0 >= n1 and n0 >= n2:
        vx, vy, vz, nn = c0x, c0y, c0z, n0
    elif n1 >= n2:
        vx, vy, vz, nn = c1x, c1y, c1z, n1
    else:
        vx, vy, vz, nn = c2x, c2y, c2z, n2
    if nn <= 1e-300:
        return 0.0, 0.0, 0.0, l_min, l_mid, l_max
    nn = np.sqrt(nn)
    return vx / nn, vy / nn, vz / nn, l_min, l_mid, l_max


@njit(cache=True, inline="always")
def _k_nearest(points, cell_start, lo, cell, dims, x, y, z, max_d2, reach, best_d2, best):
    """Fill ``best`` (k,) with the slots of the k sorted points nearest to (x, y, z), nearest first.

    ``best_d2`` (k,) gets their squared distances; -1 / inf pad where fewer than k lie within
    ``max_d2`` (squared) and ``reach`` cells. The cells are searched in growing rings (Chebyshev
    distance 0, 1, ... reach from the point's cell) and the search stops once the k-th nearest
    found is nearer than anything an unopened ring could hold, so a fine grid (a few points a
    cell) costs a few rings per point instead of every cell within the radius. A point at the
    same distance as one found earlier comes after it (an exact tie is kept in search order).
    The one k-nearest search of :func:`estimate_normals` and
    :func:`addon.core.denoise.neighbour_lists`.
    """
    k = len(best)
    for j in range(k):
        best_d2[j] = np.inf
        best[j] = -1
    cx = min(max(int(np.floor((x - lo[0]) / cell)), 0), dims[0] - 1)
    cy = min(max(int(np.floor((y - lo[1]) / cell)), 0), dims[1] - 1)
    cz = min(max(int(np.floor((z - lo[2]) / cell)), 0), dims[2] - 1)
    # the point's offsets inside its own cell: the nearest face of the ring-r block is at
    # r * cell + the smallest of them
    fx = x - (lo[0] + cx * cell)
    fy = y - (lo[1] + cy * cell)
    fz = z - (lo[2] + cz * cell)
    inner = max(min(min(fx, cell - fx), min(min(fy, cell - fy), min(fz, cell - fz))), 0.0)
    for r in range(reach + 1):
        for ix in range(max(cx - r, 0), min(cx + r, dims[0] - 1) + 1):
            ex = ix == cx - r or ix == cx + r
            for iy in range(max(cy - r, 0), min(cy + r, dims[1] - 1) + 1):
                exy = ex or iy == cy - r or iy == cy + r
                base = (ix * dims[1] + iy) * dims[2]
                for iz in range(max(cz - r, 0), min(cz + r, dims[2] - 1) + 1):
                    if not (exy or iz == cz - r or iz == cz + r):
                        continue            # inside the ring: opened before
                    c = base + iz
                    for s in range(cell_start[c], cell_start[c + 1]):
                        dx = points[s, 0] - x
                        dy = points[s, 1] - y
                        dz = points[s, 2] - z
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 > max_d2 or d2 >= best_d2[k - 1]:
                            continue
                        # k best so far, kept sorted by distance (insertion into a short array)
                        j = k - 1
                        while j > 0 and best_d2[j - 1] > d2:
                            best_d2[j] = best_d2[j - 1]
                            best[j] = best[j - 1]
                            j -= 1
                        best_d2[j] = d2
                        best[j] = s
        bound = r * cell + inner             # nothing unopened is nearer than this
        if best_d2[k - 1] <= bound * bound or bound * bound >= max_d2:
            break


@njit(cache=True, parallel=True)
def _knn_kernel(points, cell_start, items, lo, cell, dims, k, max_d2, reach):
    """(n, k) int64: the caller's ids of each sorted point's k nearest (itself included), -1 pad."""
    n = len(points)
    out = np.full((n, k), -1, np.int64)
    for p in prange(n):
        best_d2 = np.empty(k)
        best = np.empty(k, np.int64)
        _k_nearest(points, cell_start, lo, cell, dims, points[p, 0], points[p, 1], points[p, 2], max_d2,
                   reach, best_d2, best)
        for j in range(k):
            if best[j] >= 0:
                out[items[p], j] = items[best[j]]
    return out


@njit(cache=True, parallel=True)
def _normals_kernel(points, cell_start, lo, cell, dims, k, max_d2, reach):
    """PCA normal and surface variation of each sorted point from its k nearest within reach
    (:func:`_k_nearest`)."""
    n = len(points)
    normals = np.zeros((n, 3))
    curvature = np.zeros(n)
    for p in prange(n):
        best_d2 = np.empty(k)
        best = np.empty(k, np.int64)
        _k_nearest(points, cell_start, lo, cell, dims, points[p, 0], points[p, 1], points[p, 2], max_d2,
                   reach, best_d2, best)
        m = 0
        mx = 0.0
        my = 0.0
        mz = 0.0
        for j in range(k):
            if best[j] >= 0:
                m += 1
                mx += points[best[j], 0]
                my += points[best[j], 1]
                mz += points[best[j], 2]
        if m < 3:
            continue
        mx /= m
        my /= m
        mz /= m
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0
        for j in range(k):
            s = best[j]
            if s < 0:
                continue
            dx = points[s, 0] - mx
            dy = points[s, 1] - my
            dz = points[s, 2] - mz
            c00 += dx * dx
            c01 += dx * dy
            c02 += dx * dz
            c11 += dy * dy
            c12 += dy * dz
            c22 += dz * dz
        nx, ny, nz, l0, l1, l2 = _smallest_eigenvector(c00, c01, c02, c11, c12, c22)
        total = l0 + l1 + l2
        if total <= 0.0 or nx * nx + ny * ny + nz * nz == 0.0:
            continue
        normals[p, 0] = nx
        normals[p, 1] = ny
        normals[p, 2] = nz
        curvature[p] = max(l0, 0.0) / total
    return normals, curvature
