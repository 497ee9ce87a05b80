"""Triangle-mesh input checks on flat arrays.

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
