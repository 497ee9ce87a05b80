"""Depth jumps: triangles whose edges join a surface to one behind it."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import denoise as dn
from .options import JUMP_BEAM_DEG, JUMP_EDGE_SLACK, JUMP_SIGMAS, JUMP_UNFITTED_FOOTPRINTS


@njit(cache=True, parallel=True)
def _jump_kernel(points, triangles, normals, offsets, noise, fitted, origin, sigmas, slack, cos_beam,
                 step, long_jump):
    """keep (m,) bool: False where a triangle edge jumps in depth (see the module)."""
    m = len(triangles)
    keep = np.ones(m, np.bool_)
    for t in prange(m):
        for c in range(3):
            v = triangles[t, c]
            w = triangles[t, (c + 1) % 3]
            ex = points[w, 0] - points[v, 0]
            ey = points[w, 1] - points[v, 1]
            ez = points[w, 2] - points[v, 2]
            length = math.sqrt(ex * ex + ey * ey + ez * ez)
            if length <= 0.0:
                continue
            bx = 0.5 * (points[w, 0] + points[v, 0]) - origin[0]
            by = 0.5 * (points[w, 1] + points[v, 1]) - origin[1]
            bz = 0.5 * (points[w, 2] + points[v, 2]) - origin[2]
            bn = math.sqrt(bx * bx + by * by + bz * bz)
            if bn <= 0.0 or abs(ex * bx + ey * by + ez * bz) < cos_beam * length * bn:
                continue
            # an end without a fitted plane (clutter, dropouts around it) cannot vouch for
            # the edge: it is off when the edge climbs more than long_jump footprints in range
            rv = math.sqrt((points[v, 0] - origin[0]) ** 2 + (points[v, 1] - origin[1]) ** 2
                           + (points[v, 2] - origin[2]) ** 2)
            rw = math.sqrt((points[w, 0] - origin[0]) ** 2 + (points[w, 1] - origin[1]) ** 2
                           + (points[w, 2] - origin[2]) ** 2)
            long_edge = abs(rw - rv) > long_jump * step * min(rv, rw)
            if fitted[v]:
                off_v = abs(normals[v, 0] * points[w, 0] + normals[v, 1] * points[w, 1]
                            + normals[v, 2] * points[w, 2] - offsets[v]) > sigmas * noise[v] + slack * length
            else:
                off_v = long_edge
            if fitted[w]:
                off_w = abs(normals[w, 0] * points[v, 0] + normals[w, 1] * points[v, 1]
                            + normals[w, 2] * points[v, 2] - offsets[w]) > sigmas * noise[w] + slack * length
            else:
                off_w = long_edge
            if off_v and off_w:
                keep[t] = False
                break
    return keep


def drop_depth_jumps(points, triangles, fit: dn.StationFit, origin) -> np.ndarray:
    """keep (m,) bool for one station's triangles (indices into its points): no depth jumps."""
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.ones(0, bool)
    from ..scanmesh import angular_step

    points = np.ascontiguousarray(points, np.float64)
    origin = np.asarray(origin, np.float64)
    step = angular_step(points - origin, triangles, sample=20_000)
    return _jump_kernel(points, triangles,
                        np.ascontiguousarray(fit.normals, np.float64), fit.offsets,
                        np.ascontiguousarray(fit.noise, np.float64), fit.fitted,
                        origin, JUMP_SIGMAS, JUMP_EDGE_SLACK,
                        math.cos(math.radians(JUMP_BEAM_DEG)), step, JUMP_UNFITTED_FOOTPRINTS)
