"""Measuring second layers: the share of a mesh's area with another layer close along its normal."""

from __future__ import annotations

import math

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



#: Probes of :func:`covered_layers` (barycentric): the centroids of the four quarters the edge
#: midpoints cut a triangle into, the middle quarter's first. Inside the triangle, so a segment
#: from one meets none of its neighbours (probes on corners met every triangle of the ring,
#: each a walk through the grid: 9 of the 300 k demo's 15 s fusion).
_LAYER_PROBES = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                          [1 / 6, 1 / 6, 2 / 3]])


@njit(cache=True, parallel=True)
def _covered_kernel(corners, probes, need, reach, tri_normals, tri_station, tri_priority, cos_normal,
                    v0, e1, e2, lo, cell, dims, cell_start, cell_items, out):
    """out[k] = True when at least ``need`` of triangle k's probes (barycentric ``probes``) have
    on their normal segment (``reach[k]`` each way) a triangle of another station with a higher
    priority (ties: the lower station) facing the same way (cosine of the normals at least
    ``cos_normal``). The grid's triangles are the rows of ``corners``."""
    n_probes = len(probes)
    for k in prange(len(corners)):
        station = tri_station[k]
        priority = tri_priority[k]
        nx, ny, nz = tri_normals[k, 0], tri_normals[k, 1], tri_normals[k, 2]
        eps = 1e-9 * (1.0 + reach[k])
        hits = 0
        for s in range(n_probes):
            if hits + n_probes - s < need:
                break                    # too few probes left to reach ``need``
            px = probes[s, 0] * corners[k, 0, 0] + probes[s, 1] * corners[k, 1, 0] + probes[s, 2] * corners[k, 2, 0]
            py = probes[s, 0] * corners[k, 0, 1] + probes[s, 1] * corners[k, 1, 1] + probes[s, 2] * corners[k, 2, 1]
            pz = probes[s, 0] * corners[k, 0, 2] + probes[s, 1] * corners[k, 1, 2] + probes[s, 2] * corners[k, 2, 2]
            covered = False
            for side in (1.0, -1.0):
                t_start = eps            # past the own triangle, which the probe lies on
                for _ in range(16):      # step past the own station's and the lower triangles
                    t, tri = _trace(px, py, pz, side * nx, side * ny, side * nz, t_start, reach[k],
                                    v0, e1, e2, lo, cell, dims, cell_start, cell_items)
                    if tri < 0:
                        break
                    other = tri_station[tri]
                    if other != station and (tri_priority[tri] > priority or
                                             (tri_priority[tri] == priority and other < station)):
                        cos = (nx * tri_normals[tri, 0] + ny * tri_normals[tri, 1]
                               + nz * tri_normals[tri, 2])
                        if cos >= cos_normal:
                            covered = True
                            break
                    t_start = t + eps
                if covered:
                    break
            if covered:
                hits += 1
        out[k] = hits >= need


def covered_layers(positions, triangles, station, priority, reach, *, cos_normal: float = 0.5,
                   share: float = 0.5):
    """(m,) bool: the triangles that lie (mostly) over a better station's surface: a second layer.

    A triangle is covered when, at ``share`` of its probes at least (the centroids of its four
    quarters), the normal segment (``reach`` each way) meets a triangle of another station that
    faces the same way (normals within ``acos(cos_normal)``) and has the higher ``priority`` (the
    lower station index on a tie). Wherever a covered triangle lay, a better one of another
    station lies within ``reach`` over most of it (the best one at any spot is covered by
    nothing), so dropping them leaves at most slits narrower than a triangle, which the
    fusion's hole closing fills. Opposite sides of a thin sheet face apart and do not cover each
    other.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
        Each triangle's corners are one station's points.
    station : (m,) int
        Station of each triangle.
    priority : (m,) float
        How good each triangle's measurement is (the fusion's confidence at its corners).
    reach : (m,) float
        Thickness within which another layer counts, each way along the normal.
    cos_normal : float
    share : float
        Share of the probes that must be covered.

    Returns
    -------
    (m,) bool
    """
    from ..spatial_grid import build_grid

    positions = np.asarray(positions, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
    station = np.asarray(station, np.int64)
    out = np.zeros(len(tri), np.bool_)
    if len(tri) == 0 or len(np.unique(station)) < 2:
        return out
    reach = np.asarray(reach, np.float64)
    # only triangles with another station's points nearby can be covered or cover: voxels of
    # twice the reach (a few long grazing edges clipped to it), each station's voxels grown by
    # one, and a triangle is a candidate when a corner lies where another station's grown voxels
    # are (a covering triangle's corners lie within the reach plus its edges of the probe)
    size = 2.0 * max(float(np.percentile(reach, 99)), 1e-12)
    reach = np.minimum(reach, size / 2.0)
    lo = positions.min(axis=0)
    used = np.unique(tri)
    cells = np.floor((positions[used] - lo) / size).astype(np.int64) + 1
    dims = cells.max(axis=0) + 2
    key = np.zeros(len(positions), np.int64)
    key[used] = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    vertex_station = np.full(len(positions), -1, np.int64)
    vertex_station[tri.ravel()] = np.repeat(station, 3)
    offsets = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
    steps = (offsets[:, 0] * dims[1] + offsets[:, 1]) * dims[2] + offsets[:, 2]
    grown = []
    for s in np.unique(station):
        own = np.unique(key[used[vertex_station[used] == s]])
        grown.append(np.unique((own[:, None] + steps[None]).ravel()))
    all_keys, counts = np.unique(np.concatenate(grown), return_counts=True)
    shared = all_keys[counts >= 2]
    near = np.zeros(len(positions), np.bool_)
    near[used] = np.isin(key[used], shared)
    cand = np.flatnonzero(near[tri].any(axis=1))
    if len(cand) == 0:
        return out
    ct = tri[cand]
    corners = positions[ct]                                         # (k, 3, 3)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(area, 1e-300)[:, None]
    grid = build_grid(positions, ct)
    hit = np.zeros(len(ct), np.bool_)
    need = max(1, int(math.ceil(share * len(_LAYER_PROBES) - 1e-9)))
    _covered_kernel(np.ascontiguousarray(corners), _LAYER_PROBES, need,
                    np.ascontiguousarray(reach[cand]), np.ascontiguousarray(normals),
                    np.ascontiguousarray(station[cand]),
                    np.ascontiguousarray(np.asarray(priority, np.float64)[cand]), float(cos_normal),
                    grid.v0, grid.e1, grid.e2, grid.lo, grid.cell, grid.dims, grid.cell_start,
                    grid.cell_items, hit)
    # a degenerate triangle has no normal to look along: it stays
    out[cand] = hit & (area > 0)
    return out
