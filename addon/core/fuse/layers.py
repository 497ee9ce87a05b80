"""Measuring second layers: the share of a mesh's area with another layer close along its normal."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..scanner import _trace


@njit(cache=True, parallel=True)
def _layer_kernel(samples, sample_tri, normals, reach, triangles, v0, e1, e2, lo, cell, dims,
                  cell_start, cell_items, out):
    """out[s] = True when the normal segment of sample s meets a triangle not touching its own."""
    from_tri = triangles
    for s in prange(len(samples)):
        out[s] = False
        own = sample_tri[s]
        a, b, c = from_tri[own, 0], from_tri[own, 1], from_tri[own, 2]
        for side in (1.0, -1.0):
            dx, dy, dz = side * normals[s, 0], side * normals[s, 1], side * normals[s, 2]
            t_start = 1e-9 * (1.0 + reach[s])
            for _ in range(8):          # step past triangles of the own 1-ring
                t, tri = _trace(samples[s, 0], samples[s, 1], samples[s, 2], dx, dy, dz, t_start,
                                reach[s], v0, e1, e2, lo, cell, dims, cell_start, cell_items)
                if tri < 0:
                    break
                touches = False
                for k in range(3):
                    w = from_tri[tri, k]
                    if w == a or w == b or w == c:
                        touches = True
                if not touches:
                    out[s] = True
                    break
                t_start = t + 1e-9 * (1.0 + reach[s])
            if out[s]:
                break


def double_layer_fraction(positions, triangles, thickness, *, n_samples: int = 200_000,
                          seed: int = 0) -> float:
    """Fraction of a mesh's area that has another layer of the same mesh close along its normal.

    Random points are drawn on the triangles by area; from each a segment runs both ways along
    its triangle's normal, ``thickness`` long each way. A sample is on a double layer when the
    segment crosses a triangle that shares no corner with its own (so the own triangle's
    neighbours on a bent surface do not count). Two overlapping scans of one wall, not zipped,
    give about the overlap's share of the area; one clean surface gives (nearly) 0.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
    thickness : float or (m,) float
        Search distance along the normal (e.g. 3 sigma of the range noise), per triangle or one.
    n_samples : int
        Sample count (the result's standard error is about sqrt(f (1 - f) / n_samples)).
    seed : int

    Returns
    -------
    float in [0, 1]
    """
    from ..spatial_grid import build_grid

    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        return 0.0
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    if not area2.sum() > 0:
        return 0.0
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(triangles), size=int(n_samples), p=area2 / area2.sum())
    r1, r2 = rng.random(len(pick)), rng.random(len(pick))
    flip = r1 + r2 > 1.0
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    samples = a[pick] + r1[:, None] * (b - a)[pick] + r2[:, None] * (c - a)[pick]
    normals = cross[pick] / area2[pick, None]
    reach = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (len(triangles),))[pick]
    grid = build_grid(positions, triangles)
    out = np.zeros(len(pick), np.bool_)
    _layer_kernel(np.ascontiguousarray(samples), pick.astype(np.int64), np.ascontiguousarray(normals),
                  np.ascontiguousarray(reach), triangles, grid.v0, grid.e1, grid.e2, grid.lo,
                  grid.cell, grid.dims, grid.cell_start, grid.cell_items, out)
    return float(out.mean())
