"""Accuracy of a reconstruction: distances from a mesh (or points) to a ground-truth mesh.

Works on flat arrays: query points (q, 3) and a reference triangle mesh (positions (n, 3),
triangles (m, 3)). The reference triangles are binned by bounding box into the uniform grid of
:func:`addon.core.scanner.build_grid`; each query searches rings of cells around its own cell
and stops once no unvisited cell can hold anything closer (ring ``r`` is at least
``r * cell`` away). The exact point-to-triangle distance is Ericson's closest-point test
(*Real-Time Collision Detection*, 2005, section 5.1.5). The kernel is numba, parallel over
queries.

:func:`mesh_accuracy` samples the reconstructed mesh at its vertices and at area-weighted random
points on its triangles (so a triangle that bridges a hole counts, not just its corners) and
reports the mean, RMS, 95th percentile and maximum in millimetres. Coordinates must be in the
same frame: add a Blender object's ``scanreel_offset`` back first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scanner import TriangleGrid, build_grid

try:
    from numba import njit, prange
except ImportError:  # pragma: no cover
    njit = None
    prange = range


@dataclass(frozen=True)
class AccuracyReport:
    """Distance statistics in millimetres over ``n_samples`` sample points."""

    mean_mm: float
    rms_mm: float
    p95_mm: float
    max_mm: float
    n_samples: int

    def __str__(self) -> str:
        return (f"mean {self.mean_mm:.2f} mm, RMS {self.rms_mm:.2f} mm, "
                f"95% {self.p95_mm:.2f} mm, max {self.max_mm:.2f} mm ({self.n_samples} samples)")


def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from p to triangle abc (Ericson 5.1.5, Voronoi regions of the corners,
    edges and face)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        else:
            vc = d1 * d4 - d3 * d2
            if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
                v = d1 / (d1 - d3)
                qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
            else:
                cpx, cpy, cpz = px - cx, py - cy, pz - cz
                d5 = abx * cpx + aby * cpy + abz * cpz
                d6 = acx * cpx + acy * cpy + acz * cpz
                if d6 >= 0.0 and d5 <= d6:
                    qx, qy, qz = cx, cy, cz
                else:
                    vb = d5 * d2 - d1 * d6
                    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
                        w = d2 / (d2 - d6)
                        qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
                    else:
                        va = d3 * d6 - d5 * d4
                        if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
                            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
                            qx = bx + w * (cx - bx)
                            qy = by + w * (cy - by)
                            qz = bz + w * (cz - bz)
                        else:
                            denom = va + vb + vc
                            if denom == 0.0:       # zero-area triangle: fall back to corner a
                                qx, qy, qz = ax, ay, az
                            else:
                                v = vb / denom
                                w = vc / denom
                                qx = ax + abx * v + acx * w
                                qy = ay + aby * v + acy * w
                                qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz


def _distances_py(queries, v0, e1, e2, lo, cell, dims, cell_start, cell_items, out):
    """Unsigned distance from each query (q, 3) to the binned triangles, into ``out`` (q,)."""
    max_ring = max(dims[0], max(dims[1], dims[2]))
    for k in prange(queries.shape[0]):
        px, py, pz = queries[k, 0], queries[k, 1], queries[k, 2]
        cx = min(max(int(math.floor((px - lo[0]) / cell)), 0), dims[0] - 1)
        cy = min(max(int(math.floor((py - lo[1]) / cell)), 0), dims[1] - 1)
        cz = min(max(int(math.floor((pz - lo[2]) / cell)), 0), dims[2] - 1)
        # Distance from p to the faces of its own cell: ring r + 1 is at least r * cell + margin away.
        margin = math.inf
        for a, pa, ca in ((0, px, cx), (1, py, cy), (2, pz, cz)):
            low = pa - (lo[a] + ca * cell)
            margin = min(margin, low, cell - low)
        margin = max(margin, 0.0)
        best = math.inf
        for ring in range(max_ring + 1):
            for ix in range(cx - ring, cx + ring + 1):
                if ix < 0 or ix >= dims[0]:
                    continue
                for iy in range(cy - ring, cy + ring + 1):
                    if iy < 0 or iy >= dims[1]:
                        continue
                    # Only the shell of the cube: inner cells were done in earlier rings.
                    on_shell_xy = abs(ix - cx) == ring or abs(iy - cy) == ring
                    for iz in range(cz - ring, cz + ring + 1):
                        if iz < 0 or iz >= dims[2]:
                            continue
                        if not on_shell_xy and abs(iz - cz) != ring:
                            continue
                        c = (ix * dims[1] + iy) * dims[2] + iz
                        for p in range(cell_start[c], cell_start[c + 1]):
                            t = cell_items[p]
                            ax, ay, az = v0[t, 0], v0[t, 1], v0[t, 2]
                            d2 = _closest_on_triangle(px, py, pz, ax, ay, az,
                                                      ax + e1[t, 0], ay + e1[t, 1], az + e1[t, 2],
                                                      ax + e2[t, 0], ay + e2[t, 1], az + e2[t, 2])
                            if d2 < best:
                                best = d2
            # Cells in ring + 1 and beyond are at least ring * cell + margin away.
            if best <= (ring * cell + margin) ** 2:
                break
        out[k] = math.sqrt(best)


if njit is not None:
    _closest_on_triangle = njit(cache=True, inline="always")(_closest_on_triangle)
    _distances = njit(cache=True, parallel=True)(_distances_py)
else:  # pragma: no cover
    _distances = _distances_py


def point_distances(queries, positions=None, triangles=None, *, grid: TriangleGrid | None = None):
    """Distance from each query point to the nearest point of a triangle mesh.

    Parameters
    ----------
    queries : (q, 3) float
        Points to measure.
    positions : (n, 3) float, triangles : (m, 3) int
        Reference mesh (ignored when ``grid`` is given).
    grid : TriangleGrid, optional
        Reference mesh already binned (reuse it for many calls).

    Returns
    -------
    distances : (q,) float64
        Unsigned Euclidean distances, in the units of the inputs.
    """
    queries = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(queries).all():
        raise ValueError("query points contain NaN or inf")
    if grid is None:
        if positions is None or triangles is None:
            raise ValueError("give the reference mesh (positions, triangles) or a grid")
        grid = build_grid(positions, triangles)
    out = np.empty(len(queries), np.float64)
    if len(queries):
        _distances(queries, grid.v0, grid.e1, grid.e2, grid.lo, grid.cell, grid.dims,
                   grid.cell_start, grid.cell_items, out)
    return out


def sample_mesh(positions, triangles, n_samples: int, rng: np.random.Generator):
    """Area-weighted uniform random points on a triangle mesh: (n_samples, 3) float64."""
    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if n_samples <= 0 or len(triangles) == 0:
        return np.empty((0, 3))
    a, b, c = (positions[triangles[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = area.sum()
    if not total > 0:
        return np.empty((0, 3))
    pick = rng.choice(len(triangles), size=n_samples, p=area / total)
    r1, r2 = rng.random(n_samples), rng.random(n_samples)
    flip = r1 + r2 > 1.0                       # fold the unit square onto the triangle
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    return a[pick] + r1[:, None] * (b - a)[pick] + r2[:, None] * (c - a)[pick]


def summarize(distances, scale_to_mm: float = 1000.0) -> AccuracyReport:
    """Mean, RMS, 95th percentile and maximum of ``distances`` (q,), converted to mm."""
    d = np.asarray(distances, dtype=np.float64) * scale_to_mm
    if len(d) == 0:
        raise ValueError("no sample points to measure")
    return AccuracyReport(float(d.mean()), float(np.sqrt(np.mean(d * d))),
                          float(np.percentile(d, 95)), float(d.max()), int(len(d)))


def mesh_accuracy(positions, triangles, truth_positions, truth_triangles, *,
                  n_surface_samples: int | None = None, seed: int = 0,
                  units_to_mm: float = 1000.0, grid: TriangleGrid | None = None) -> AccuracyReport:
    """Distance from a reconstructed mesh to the ground-truth mesh, in millimetres.

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
        Reconstructed mesh. ``triangles`` may have zero rows (a point cloud: vertices only).
    truth_positions : (n', 3) float, truth_triangles : (m', 3) int
        Ground truth, same frame and units.
    n_surface_samples : int, optional
        Random points on the reconstruction's triangles added to its vertices (default: as many
        as vertices, at most 2 M).
    seed : int
        For the surface samples.
    units_to_mm : float
        1000 for metres.
    grid : TriangleGrid, optional
        The ground truth already binned with :func:`~addon.core.scanner.build_grid`.

    Returns
    -------
    AccuracyReport
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(positions)):
        raise ValueError(f"reconstructed triangles index outside 0..{len(positions) - 1}")
    if n_surface_samples is None:
        n_surface_samples = min(len(positions), 2_000_000) if len(triangles) else 0
    samples = sample_mesh(positions, triangles, n_surface_samples, np.random.default_rng(seed))
    corners = positions[np.unique(triangles)] if len(triangles) else positions
    queries = np.concatenate([corners, samples])
    if grid is None:
        grid = build_grid(truth_positions, truth_triangles)
    return summarize(point_distances(queries, grid=grid), units_to_mm)
