"""Distances between two triangle meshes: symmetric Hausdorff and RMS by surface sampling.

Both meshes are ``positions`` (n, 3) float64 plus ``triangles`` (m, 3) int. Points are sampled
on one surface (its vertices plus area-weighted random points) and their exact distance to the
other surface is found with the uniform-grid search of :mod:`addon.core.accuracy` (triangle
bounding boxes in growing shells of cells, Ericson's exact point-to-triangle distance), so no
KD-tree (and no scipy, which Blender lacks) is needed. This is what Metro (Cignoni, Rocchini,
Scopigno 1998) measures.
"""

from __future__ import annotations

import numpy as np

from .accuracy import point_distances
from .scanner import build_grid


def point_mesh_distance(points, positions, triangles) -> np.ndarray:
    """Distance from each point to the nearest point of a triangle mesh.

    The search is :func:`addon.core.accuracy.point_distances` (uniform grid of triangle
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


def sample_surface(positions, triangles, n_samples: int, seed: int = 0) -> np.ndarray:
    """The used vertices plus ``n_samples`` area-weighted uniform points on the triangles,
    (n_used + n_samples, 3) float64."""
    P = np.asarray(positions, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = areas.sum()
    if n_samples <= 0 or total <= 0:
        return P[np.unique(T)]
    tri = rng.choice(len(T), size=n_samples, p=areas / total)
    r1 = np.sqrt(rng.random(n_samples))[:, None]
    r2 = rng.random(n_samples)[:, None]
    pts = (1 - r1) * a[tri] + r1 * (1 - r2) * b[tri] + r1 * r2 * c[tri]
    return np.concatenate([P[np.unique(T)], pts])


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
