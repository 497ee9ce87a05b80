"""Triangle-mesh checks and clean-up on flat arrays.

A mesh here is ``positions`` (n, 3) float64 plus ``triangles`` (m, 3) int32, counter-clockwise
seen from the side the normal points to. Functions never modify their inputs.
"""

from __future__ import annotations

import numpy as np


def check_triangles(triangles: np.ndarray, n_vertices: int, what: str = "mesh") -> np.ndarray:
    """Return ``triangles`` as a C-contiguous (m, 3) int32 array or raise ValueError.

    Parameters
    ----------
    triangles : (m, 3) int-like
    n_vertices : int
    what : str
        Name used in the error message (a file or object name).
    """
    triangles = np.asarray(triangles)
    if triangles.size == 0:
        return np.zeros((0, 3), np.int32)
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"{what}: triangles must be (m, 3), got shape {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer):
        raise ValueError(f"{what}: triangle indices must be integers, got {triangles.dtype}")
    low, high = int(triangles.min()), int(triangles.max())
    if low < 0 or high >= n_vertices:
        raise ValueError(f"{what}: triangle index out of range [{low}, {high}] for {n_vertices} vertices")
    return np.ascontiguousarray(triangles, dtype=np.int32)


def check_positions(positions: np.ndarray, what: str = "mesh") -> np.ndarray:
    """Return ``positions`` as (n, 3) float64 or raise ValueError on a bad shape, NaN or inf."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"{what}: positions must be (n, 3), got shape {positions.shape}")
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what}: {int(bad.sum())} vertices have NaN or infinite coordinates "
                         f"(first is vertex {first})")
    return positions


def triangle_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unnormalised normals (twice the area vector), (m, 3) float64."""
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def triangle_areas(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area of every triangle, (m,) float64."""
    return 0.5 * np.linalg.norm(triangle_normals(positions, triangles), axis=1)


def is_degenerate(positions: np.ndarray, triangles: np.ndarray, area_eps: float = 0.0) -> np.ndarray:
    """(m,) bool: True where a triangle repeats a vertex or has area <= area_eps."""
    repeated = ((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                | (triangles[:, 2] == triangles[:, 0]))
    return repeated | (triangle_areas(positions, triangles) <= area_eps)


def edge_use_counts(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many triangles use each.

    Returns
    -------
    edges : (k, 2) int32, ``a < b``, sorted.
    counts : (k,) int64. 1 is a boundary edge, 2 manifold interior, > 2 non-manifold.
    """
    triangles = np.asarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.zeros((0, 2), np.int32), np.zeros(0, np.int64)
    pairs = np.stack([triangles, triangles[:, [1, 2, 0]]], axis=-1).reshape(-1, 2)
    pairs.sort(axis=1)
    edges, counts = np.unique(pairs, axis=0, return_counts=True)
    return edges.astype(np.int32), counts


def duplicate_triangles(triangles: np.ndarray) -> np.ndarray:
    """(m,) bool: True for every triangle whose vertex set already appeared earlier."""
    if len(triangles) == 0:
        return np.zeros(0, bool)
    key = np.sort(triangles, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    dup = np.ones(len(triangles), bool)
    dup[first] = False
    return dup


def compact(positions: np.ndarray, triangles: np.ndarray):
    """Drop vertices that no triangle uses.

    Returns
    -------
    positions : (n', 3) float64
    triangles : (m, 3) int32, reindexed
    birth_vertex : (n',) int32, index of each kept vertex in the input
    """
    used, inverse = np.unique(np.asarray(triangles).ravel(), return_inverse=True)
    return (positions[used], inverse.reshape(-1, 3).astype(np.int32), used.astype(np.int32))


def fan_triangulate(face_sizes: np.ndarray, face_vertices: np.ndarray) -> np.ndarray:
    """Triangulate polygons as fans from their first corner.

    Parameters
    ----------
    face_sizes : (f,) int, corners per face (>= 3).
    face_vertices : (sum(face_sizes),) int, the corners of all faces in order.

    Returns
    -------
    triangles : (sum(face_sizes - 2), 3) int32
    """
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    face_vertices = np.asarray(face_vertices, dtype=np.int64)
    if len(face_sizes) == 0:
        return np.zeros((0, 3), np.int32)
    if face_sizes.min() < 3:
        raise ValueError(f"face with {int(face_sizes.min())} corners cannot be triangulated")
    starts = np.zeros(len(face_sizes), np.int64)
    np.cumsum(face_sizes[:-1], out=starts[1:])
    n_tris = face_sizes - 2
    owner = np.repeat(np.arange(len(face_sizes)), n_tris)
    local = np.arange(int(n_tris.sum())) - np.repeat(np.cumsum(n_tris) - n_tris, n_tris)
    first = starts[owner]
    triangles = np.stack([face_vertices[first], face_vertices[first + local + 1],
                          face_vertices[first + local + 2]], axis=1)
    return triangles.astype(np.int32)
