"""Support: triangles off every plane their corners measured."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .options import JUMP_SIGMAS, SUPPORT_TILT_SLACK


def unsupported_triangles(positions, triangles, normals, anchors, noise, *, sigmas: float = JUMP_SIGMAS,
                          error=None, tilt_slack: float = SUPPORT_TILT_SLACK):
    """(m,) bool: triangles off every plane their corners measured, by more than the noise allows.

    The centroid and the edge midpoints of each triangle are compared with the planes of its
    corners (fitted or borrowed, :func:`borrow_planes`); each such point takes its distance to
    the nearest of those planes. A triangle whose worst point is off by more than its own error
    allows is not what any of its corners saw: it cuts a corner that is finer than the beam
    spacing (a marker on a wall, a grazing soffit meeting a wall) and is better left out than
    kept as a chamfer. Triangles without any corner plane are kept.

    The allowance of a probe point ``sum_k w_k p_k`` is ``sigmas`` times its own error,
    ``sqrt(sum_k (w_k e_k)^2)`` for the corners' position errors ``e_k`` (a denoised corner is
    known better than the scanner's noise, a raw one only to it), plus ``tilt_slack`` times the
    longest edge for the planes' own tilt error. A fixed ``sigmas`` x noise would let chamfers
    of up to 9 cm through at the demo's 23 m ranges (noise 22.6 mm).

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
    normals : (n, 3) float
        Plane normal per vertex, zero where none.
    anchors : (n, 3) float
        A point on each vertex's plane.
    noise : (n,) float
        The scanner's range noise at each vertex.
    error : (n,) float, optional
        Position error of each vertex along the surface normal (default: ``noise``).
    """
    triangles = np.ascontiguousarray(triangles, np.int64).reshape(-1, 3)
    out = np.zeros(len(triangles), np.bool_)
    error = noise if error is None else error
    if len(triangles):
        _unsupported_kernel(np.ascontiguousarray(positions, np.float64), triangles,
                            np.ascontiguousarray(normals, np.float64),
                            np.ascontiguousarray(anchors, np.float64),
                            np.ascontiguousarray(error, np.float64), float(sigmas),
                            float(tilt_slack), out)
    return out


@njit(cache=True, parallel=True)
def _unsupported_kernel(positions, triangles, normals, anchors, error, sigmas, tilt_slack, out):
    """out[t]: see :func:`unsupported_triangles` (a numpy version took 8 s of 33 on the demo)."""
    probe = np.array([[1.0, 1.0, 1.0], [1.5, 1.5, 0.0], [0.0, 1.5, 1.5], [1.5, 0.0, 1.5]]) / 3.0
    for t in prange(len(triangles)):
        planes = 0
        longest = 0.0
        for k in range(3):
            v = triangles[t, k]
            w = triangles[t, (k + 1) % 3]
            if normals[v, 0] != 0.0 or normals[v, 1] != 0.0 or normals[v, 2] != 0.0:
                planes += 1
            longest = max(longest, math.sqrt((positions[w, 0] - positions[v, 0]) ** 2
                                             + (positions[w, 1] - positions[v, 1]) ** 2
                                             + (positions[w, 2] - positions[v, 2]) ** 2))
        if planes == 0:
            continue
        off = False
        for q in range(4):
            x = y = z = 0.0
            var = 0.0
            for k in range(3):
                v = triangles[t, k]
                x += probe[q, k] * positions[v, 0]
                y += probe[q, k] * positions[v, 1]
                z += probe[q, k] * positions[v, 2]
                var += (probe[q, k] * error[v]) ** 2
            nearest = np.inf
            for k in range(3):
                v = triangles[t, k]
                nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
                if nx == 0.0 and ny == 0.0 and nz == 0.0:
                    continue
                d = abs(nx * (x - anchors[v, 0]) + ny * (y - anchors[v, 1]) + nz * (z - anchors[v, 2]))
                nearest = min(nearest, d)
            if nearest > sigmas * math.sqrt(var) + tilt_slack * longest:
                off = True
                break
        out[t] = off
