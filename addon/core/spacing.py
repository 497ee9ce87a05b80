"""Point spacing: the typical distance between neighbouring scan points, one estimate for all.

Used to size things to the data: the point radius of imported clouds and of film renders (both
``POINT_RADIUS_PER_SPACING`` x spacing), voxel sizes, search radii. Positions are
(n, 3) float; structured stations (:class:`~addon.core.scanset.Scan` with ``grid_index``) are
measured exactly on their range-image grid, anything else by nearest neighbours of a sample.
No KD-tree (and no scipy, which Blender lacks).
"""

from __future__ import annotations

import math

import numpy as np

# A point drawn as a disc or sphere of radius 0.5 x spacing just touches its neighbours on a
# regular grid; a little more closes the gaps that jitter and oblique views open, without
# blurring detail. One factor for the viewport display and for film renders, so what the
# artist sees in the viewport is what the film shows.
POINT_RADIUS_PER_SPACING = 0.6


def estimate_spacing(positions, scans=(), n_sample: int = 400, seed: int = 0) -> float:
    """Typical distance between neighbouring points.

    Structured stations: the median distance between points in horizontally adjacent grid cells
    (every such pair, exact and cheap). Otherwise the median nearest-neighbour distance of
    ``n_sample`` random points (:func:`nearest_neighbour_spacing`).

    Parameters
    ----------
    positions : (n, 3) float
    scans : sequence of Scan, optional
        Stations over ``positions`` (a ScanSet's ``scans``); those with ``grid_index`` and
        ``grid_shape`` are measured on their grid.
    n_sample : int
        Query points of the nearest-neighbour estimate.
    seed : int

    Returns
    -------
    float
        Spacing in the units of ``positions`` (0.0 for fewer than 2 distinct points).
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(positions) < 2:
        return 0.0
    steps = []
    for scan in scans or ():
        if scan.grid_index is None or scan.grid_shape is None or scan.n_points < 2:
            continue
        g = np.asarray(scan.grid_index)
        order = np.argsort(g, kind="stable")
        g_sorted = g[order]
        adjacent = np.flatnonzero((np.diff(g_sorted) == 1)
                                  & (g_sorted[1:] % scan.grid_shape[1] != 0))
        if len(adjacent) == 0:
            continue
        p = positions[scan.slice][order]
        d = np.linalg.norm(p[adjacent + 1] - p[adjacent], axis=1)
        steps.append(d)
    if steps:
        d = np.concatenate(steps)
        return float(np.median(d[d > 0])) if np.any(d > 0) else 0.0
    return nearest_neighbour_spacing(positions, n_sample, seed)


def nearest_neighbour_spacing(positions, n_sample: int = 400, seed: int = 0) -> float:
    """Median nearest-neighbour distance of a scan's points, without a k-d tree.

    A uniform cell hash sized for about 8 points per occupied cell (the size comes from the
    occupancy of a sub-sample: scans are surfaces, so points per cell grow with its area) is
    built over the points (one argsort of the cell keys), and each of ``n_sample`` random
    query points looks for its nearest neighbour in its 27 surrounding cells. Exact for every
    query whose neighbour lies within one cell, which the cell size makes the rule.

    Parameters
    ----------
    positions : (n, 3) float
    n_sample : int
        Number of query points.
    seed : int

    Returns
    -------
    float, metres (0 for fewer than 2 distinct points).
    """
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    n = len(positions)
    if n < 2:
        return 0.0
    lo = positions.min(0)
    extent = float((positions.max(0) - lo).max())
    if extent == 0:
        return 0.0
    rng = np.random.default_rng(seed)
    sub = positions[rng.choice(n, min(n, 200_000), replace=False)] if n > 200_000 else positions
    cell = extent / 64
    for _ in range(4):
        occupied = len(np.unique(np.floor((sub - lo) / cell).astype(np.int64) @ np.array([1 << 42, 1 << 21, 1])))
        cell = max(cell * math.sqrt(8.0 * occupied / n), extent * 1e-6)   # keys fit in int64
    dims = np.floor(extent / cell).astype(np.int64) + 3

    def keys_of(cells):
        return ((cells[..., 0] + 1) * dims + cells[..., 1] + 1) * dims + cells[..., 2] + 1
    cells_all = np.floor((positions - lo) / cell).astype(np.int64)
    keys_all = keys_of(cells_all)
    m = min(n, n_sample)
    pick = rng.choice(n, m, replace=False)
    around = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(27, 3)
    wanted = keys_of(cells_all[pick][:, None, :] + around[None])          # (m, 27)
    order = np.argsort(keys_all)
    sorted_keys = keys_all[order]
    starts = np.searchsorted(sorted_keys, wanted, "left")
    stops = np.searchsorted(sorted_keys, wanted, "right")
    nearest = np.full(m, np.nan)
    for i in range(m):
        idx = order[np.concatenate([np.arange(a, b) for a, b in zip(starts[i], stops[i]) if b > a])]
        d = np.sqrt(((positions[idx] - positions[pick[i]]) ** 2).sum(1))
        d = d[d > 0]                          # itself (and exact duplicates)
        if len(d):
            nearest[i] = d.min()
    nearest = nearest[np.isfinite(nearest)]
    return float(np.median(nearest)) if len(nearest) else 0.0
