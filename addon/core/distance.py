"""Distances between points and triangle meshes, and between two meshes, by surface sampling.

Meshes are ``positions`` (n, 3) float64 plus ``triangles`` (m, 3) int; query points are (q, 3).
The reference triangles are binned by bounding box into a uniform grid
(:func:`addon.core.spatial_grid.build_grid`); each query searches rings of cells around its own
cell and stops once no unvisited cell can hold anything closer (ring ``r`` is at least
``r * cell`` away). The exact point-to-triangle distance is Ericson's closest-point test
(*Real-Time Collision Detection*, 2005, section 5.1.5). The kernel is numba, parallel over
queries, so no KD-tree (and no scipy, which Blender lacks) is needed.

:func:`sample_triangles` draws area-weighted uniform points on a surface (the one sampler of the
core); :func:`mesh_distance` measures what Metro (Cignoni, Rocchini, Scopigno 1998) measures:
symmetric Hausdorff and RMS over samples of both surfaces. :mod:`addon.core.accuracy` scores a
reconstruction against ground truth with the same pieces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .spatial_grid import TriangleGrid, build_grid


@njit(cache=True, inline="always")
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


@njit(cache=True, parallel=True)
def _distances(queries, v0, e1, e2, lo, cell, dims, cell_start, cell_items, out):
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


def point_mesh_distance(points, positions, triangles) -> np.ndarray:
    """Distance from each point to the nearest point of a triangle mesh.

    The search is :func:`point_distances` (uniform grid of triangle
    bounding boxes, shells of cells, exact point-to-triangle distance, numba-parallel over the
    points): one kernel for both the reconstruction accuracy and the simplification error.

    Parameters
    ----------
    points : (k, 3) float64
    positions : (n, 3) float64
    triangles : (m, 3) int, m >= 1

    Returns
    -------
    (k,) float64 distances.
    """
    T = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(T) == 0:
        raise ValueError("point_mesh_distance: the mesh has no triangles")
    P = np.ascontiguousarray(positions, dtype=np.float64)
    # cells of about 1.5 mean edge lengths (build_grid's default sizes cells by the box
    # volume, which on a flat or thin mesh makes them tiny and far points search thousands of
    # shells); build_grid takes the size as cells per triangle, so convert
    corners = P[T.ravel()]
    size = corners.max(axis=0) - corners.min(axis=0)
    volume = float(np.prod(np.maximum(size, 1e-9 * size.max())))
    edges = np.linalg.norm(P[T[:, 1]] - P[T[:, 0]], axis=1)
    cell = max(float(edges.mean()) * 1.5, float(size.max()) / 512.0, 1e-12)
    cell = max(cell, (volume / 64_000_000) ** (1.0 / 3.0))  # keep the cell table bounded
    grid = build_grid(P, T, cells_per_triangle=volume / (len(T) * cell ** 3))
    return point_distances(np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3),
                           grid=grid)


def sample_triangles(positions, triangles, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """Area-weighted uniform random points on a triangle mesh.

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
    n_samples : int
    rng : numpy.random.Generator
        Draws, in order: the triangle of each sample, then two uniforms per sample.

    Returns
    -------
    (n_samples, 3) float64, or (0, 3) when ``n_samples <= 0`` or the mesh has no area.
    A point is ``(1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b + sqrt(r1) r2 c`` (Osada et al. 2002).
    """
    P = np.asarray(positions, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if n_samples <= 0 or len(T) == 0:
        return np.empty((0, 3))
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = areas.sum()
    if not total > 0:
        return np.empty((0, 3))
    tri = rng.choice(len(T), size=n_samples, p=areas / total)
    r1 = np.sqrt(rng.random(n_samples))[:, None]
    r2 = rng.random(n_samples)[:, None]
    return (1 - r1) * a[tri] + r1 * (1 - r2) * b[tri] + r1 * r2 * c[tri]


def sample_surface(positions, triangles, n_samples: int, seed: int = 0) -> np.ndarray:
    """The used vertices plus ``n_samples`` area-weighted uniform points on the triangles
    (:func:`sample_triangles` with ``numpy.random.default_rng(seed)``), (n_used + n_samples, 3)
    float64."""
    P = np.asarray(positions, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    return np.concatenate([P[np.unique(T)],
                           sample_triangles(P, T, n_samples, np.random.default_rng(seed))])


def mesh_distance(positions_a, triangles_a, positions_b, triangles_b, *, n_samples=200_000,
                  seed=0, relative=True) -> dict:
    """Symmetric Hausdorff and RMS distance between two meshes (Metro-style sampling).

    Parameters
    ----------
    positions_a, positions_b : (n, 3) float64
    triangles_a, triangles_b : (m, 3) int, each non-empty
    n_samples : int
        Random points per surface, on top of its vertices.
    seed : int
    relative : bool
        Divide by the bounding-box diagonal of mesh A (the reference), as Metro reports.

    Returns
    -------
    dict with ``hausdorff`` (max over both directions), ``rms`` (root mean square over the
    samples of both directions together), ``rms_ab``, ``rms_ba``, ``mean`` and ``diagonal``.
    """
    for name, P, T in (("a", positions_a, triangles_a), ("b", positions_b, triangles_b)):
        if len(np.asarray(T).reshape(-1, 3)) == 0:
            raise ValueError(f"mesh_distance: mesh {name} has no triangles")
    sa = sample_surface(positions_a, triangles_a, n_samples, seed)
    sb = sample_surface(positions_b, triangles_b, n_samples, seed + 1)
    d_ab = point_mesh_distance(sa, positions_b, triangles_b)
    d_ba = point_mesh_distance(sb, positions_a, triangles_a)
    used = np.asarray(positions_a)[np.unique(np.asarray(triangles_a))]
    diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    scale = diagonal if (relative and diagonal > 0) else 1.0
    both = np.concatenate([d_ab, d_ba])
    return {
        "hausdorff": float(both.max()) / scale,
        "rms": float(np.sqrt(np.mean(both ** 2))) / scale,
        "rms_ab": float(np.sqrt(np.mean(d_ab ** 2))) / scale,
        "rms_ba": float(np.sqrt(np.mean(d_ba ** 2))) / scale,
        "mean": float(both.mean()) / scale,
        "diagonal": diagonal,
    }
