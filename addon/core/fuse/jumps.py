"""Depth jumps: triangles whose edges join a surface to one behind it, or to a lone return off
the surface every neighbour of it measured."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import denoise as dn
from .options import JUMP_BEAM_DEG, JUMP_EDGE_SLACK, JUMP_SIGMAS, JUMP_UNFITTED_FOOTPRINTS

#: A point without a fitted plane whose mesh neighbours all have planes, at least this many of
#: them (distinct neighbours) ...
LONE_MIN_NEIGHBOURS = 3
#: ... and that lies off every one of those planes by more than this many noise sigmas is a lone
#: return (see :func:`lone_returns`).
LONE_SIGMAS = 3.0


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


@njit(cache=True)
def _lone_kernel(points, triangles, normals, offsets, noise, fitted, sigmas, min_pairs):
    """(k,) bool: see :func:`lone_returns` (a neighbour is met once per triangle they share,
    twice inside the mesh, so ``min_pairs`` counts (vertex, neighbour) pairs per triangle)."""
    k = len(points)
    pairs = np.zeros(k, np.int64)
    near = np.zeros(k, np.bool_)
    blocked = np.zeros(k, np.bool_)
    for t in range(len(triangles)):
        for c in range(3):
            v = triangles[t, c]
            if fitted[v]:
                continue
            for d in (1, 2):
                w = triangles[t, (c + d) % 3]
                if not fitted[w]:
                    blocked[v] = True           # a planeless neighbour: no surface to judge by
                    continue
                pairs[v] += 1
                off = abs(normals[w, 0] * points[v, 0] + normals[w, 1] * points[v, 1]
                          + normals[w, 2] * points[v, 2] - offsets[w])
                if off <= sigmas * noise[v]:
                    near[v] = True
    return (pairs >= min_pairs) & ~near & ~blocked


def lone_returns(points, triangles, fit: dn.StationFit, *, sigmas: float = LONE_SIGMAS,
                 min_neighbours: int = LONE_MIN_NEIGHBOURS) -> np.ndarray:
    """(k,) bool: the points that are a one-pixel depth jump, a lone return off the surface.

    A range outlier far enough off its window's plane is refused by the fit itself (its
    residual beyond Tukey's cut, :func:`addon.core.denoise._fit_plane`) and keeps its measured
    range without a plane, as a return from another surface would. When every mesh neighbour
    of such a point has a fitted plane (``min_neighbours`` of them at least) and the point lies
    off each of them by more than ``sigmas`` noise sigmas, no surface its neighbours measured
    passes through it: its triangles join a single return to the surface around it, a depth
    jump one beam wide (4 M demo: raw points 50-54 mm, 3.5-3.7 sigmas, off the stage's back
    wall amid fitted neighbours within 7 mm of it made the mesh's worst triangles). A point
    on a corner lies on one side's planes, and a point of a small object in front of a wall
    with a neighbour of its own (planeless too) is not judged.

    Parameters
    ----------
    points : (k, 3) float64
        The station's (denoised) points; the fitted ones lie on their planes.
    triangles : (m, 3) int
        The station's triangles (indices into ``points``).
    fit : StationFit
    """
    triangles = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0 or len(points) == 0:
        return np.zeros(len(points), bool)
    return _lone_kernel(np.ascontiguousarray(points, np.float64), triangles,
                        np.ascontiguousarray(fit.normals, np.float64),
                        np.ascontiguousarray(fit.offsets, np.float64),
                        np.ascontiguousarray(fit.noise, np.float64),
                        np.ascontiguousarray(fit.fitted, np.bool_), float(sigmas), 2 * int(min_neighbours))


def drop_depth_jumps(points, triangles, fit: dn.StationFit, origin) -> np.ndarray:
    """keep (m,) bool for one station's triangles (indices into its points): no depth jumps, and
    no triangle on a lone return (:func:`lone_returns`; the hole it leaves is a dropout's)."""
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.ones(0, bool)
    from ..scanmesh import angular_step

    points = np.ascontiguousarray(points, np.float64)
    origin = np.asarray(origin, np.float64)
    step = angular_step(points - origin, triangles, sample=20_000)
    keep = _jump_kernel(points, triangles,
                        np.ascontiguousarray(fit.normals, np.float64), fit.offsets,
                        np.ascontiguousarray(fit.noise, np.float64), fit.fitted,
                        origin, JUMP_SIGMAS, JUMP_EDGE_SLACK,
                        math.cos(math.radians(JUMP_BEAM_DEG)), step, JUMP_UNFITTED_FOOTPRINTS)
    if LONE_SIGMAS > 0:
        keep &= ~lone_returns(points, triangles, fit)[triangles].any(axis=1)
    return keep
