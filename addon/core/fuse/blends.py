"""Blend planes: planes fitted across a crease, tilted between the two sides around them.

Near a concave corner a point's window holds both sides, and its robust fit may settle on a
plane between them. When one side is seen at a grazing angle (a balcony's underside from the
stalls, a ceiling from far below) that side has few or no fitted planes a few pixels along
the row or column, so :func:`addon.core.fuse.crease_side_planes` finds no candidate to swap in,
and the tilted plane then vouches for the chamfer across the corner (measured on the 300 k
demo: the worst triangles, 60-78 mm off, had corner planes tilted 20-30 degrees between the rear
wall and the balcony undersides, and the 2-ring held both sides' planes).

A plane is a *blend* when, in the ``(2 half + 1)^2`` window of the range image around its point,
the fitted plane most tilted from it (A) and the one most tilted from A (B) differ by at least
``min_sides_deg``, each is a side (at least ``min_agree`` other planes of the window lie within
``agree_deg`` of it), the point's plane lies between the two (its angles to A and to B add up to
A's angle to B, within ``between_slack_deg``) and at least ``min_tilt_deg`` from either, and the
measured point lies on A's or B's plane within ``sigmas`` noise sigmas and off the other (a
crease is two planes meeting: a smoothly curved surface such as a column lies off its
neighbours' tangent planes, and its planes between theirs are right; on a noisy stretch seen
at a grazing angle, planes 30 degrees apart occur in a window too, but both pass through the
point). A plane whose robust scatter exceeds :data:`BLEND_SCATTER` times the noise was fitted
across two surfaces: it needs neither confirmed sides nor to lie between them (where one side
is seen grazing it has one or two planes in the window, and a window whose points crowd along
the crease leaves the plane free to turn about it), only the point on one side and off the
other. The fusion drops such planes before planes are
borrowed along the mesh (:func:`addon.core.fuse.borrow_planes`), so the point takes the plane of
a neighbour on a side it lies on, and the crease is split there
(:func:`addon.core.fuse.split_crease_edges`) or the chamfer's triangles are found unsupported.
(Moving the point onto the side's plane as well was tried: on the 300 k demo RMS rose from
3.76 to 4.29 mm, as crease points then landed at planes' crossings that were no corner.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..denoise import _window
from .options import (BLEND_AGREE_DEG, BLEND_BETWEEN_SLACK_DEG, BLEND_HALF, BLEND_MIN_AGREE, BLEND_MIN_SIDES_DEG,
                      BLEND_MIN_TILT_DEG, BLEND_SIGMAS)

#: A plane whose robust scatter (``StationFit.sigma``) exceeds this many times the station's noise
#: there does not describe its window as one surface: it is a blend when the window holds two
#: planes at least BLEND_MIN_SIDES_DEG apart and the point lies on one of them and off the other,
#: without the sides' confirmation and the between test (see the module docstring). 300 k demo,
#: with crease_side_planes' RESELECT_NOISE_SCATTER: triangles over 50 mm 29 -> 23 at 1.6 and at
#: 2.0; the bunny through bun.conf, double layers 3.53 and 3.28 % (3.43 without either).
BLEND_SCATTER = 2.0


def blend_planes(points, fit, image, *, wrap: bool = False, half: int = BLEND_HALF,
                 min_sides_deg: float = BLEND_MIN_SIDES_DEG, min_tilt_deg: float = BLEND_MIN_TILT_DEG,
                 between_slack_deg: float = BLEND_BETWEEN_SLACK_DEG, sigmas: float = BLEND_SIGMAS,
                 agree_deg: float = BLEND_AGREE_DEG, min_agree: int = BLEND_MIN_AGREE,
                 scatter: float = BLEND_SCATTER):
    """The fitted points of one station whose plane is a blend (see the module), and their side.

    Parameters
    ----------
    points : (k, 3) float64
        The station's measured points (before denoising: a blend plane pulls its own point off
        the side it lies on, by up to 3 noise sigmas on the demo).
    fit : addon.core.denoise.StationFit
        Of those points (normals, offsets, noise, fitted).
    image : (rows, cols) int32
        Point index per pixel, -1 where empty.
    wrap : bool
        The columns cover a full turn.

    Returns
    -------
    side : (k,) int64
        For a blend, the point whose plane (A's or B's) passes nearer to the point; -1 elsewhere.
    """
    k = len(points)
    out = np.full(k, -1, np.int64)
    if k == 0 or half <= 0:
        return out
    _blend_kernel(np.ascontiguousarray(image, np.int32), np.ascontiguousarray(points, np.float64),
                  np.ascontiguousarray(fit.normals, np.float64), np.ascontiguousarray(fit.offsets, np.float64),
                  np.ascontiguousarray(fit.noise, np.float64), np.ascontiguousarray(fit.sigma, np.float64),
                  float(scatter), np.ascontiguousarray(fit.fitted, np.bool_),
                  int(half), bool(wrap), math.cos(math.radians(min_sides_deg)), math.radians(min_tilt_deg),
                  math.radians(between_slack_deg), float(sigmas), math.cos(math.radians(agree_deg)),
                  int(min_agree), out)
    return out


@njit(cache=True, inline="always")
def _angle(ax, ay, az, bx, by, bz):
    return math.acos(min(1.0, max(-1.0, ax * bx + ay * by + az * bz)))


@njit(cache=True, parallel=True)
def _blend_kernel(image, points, normals, offsets, noise, sigma, scatter, fitted, half, wrap, cos_sides, min_tilt,
                  slack, sigmas, cos_agree, min_agree, out):
    """out[i]: the side (A or B) whose plane blend i lies on, else left (see :func:`blend_planes`)."""
    rows, cols = image.shape
    size = (2 * half + 1) ** 2
    for r in prange(rows):
        found = np.empty(size, np.int64)
        slots = np.empty(size, np.int64)
        planes = np.empty(size, np.int64)
        for c in range(cols):
            i = image[r, c]
            if i < 0 or not fitted[i]:
                continue
            # the window's fitted planes, walked once for the three searches below
            n_planes = 0
            for w in range(_window(image, r, c, half, wrap, found, slots)):
                if fitted[found[w]]:
                    planes[n_planes] = found[w]
                    n_planes += 1
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
            # A: the window's plane most tilted from the own one
            ja = -1
            low = 2.0
            for w in range(n_planes):
                j = planes[w]
                d = nx * normals[j, 0] + ny * normals[j, 1] + nz * normals[j, 2]
                if d < low:
                    low = d
                    ja = j
            if ja < 0:
                continue
            ax, ay, az = normals[ja, 0], normals[ja, 1], normals[ja, 2]
            if _angle(nx, ny, nz, ax, ay, az) < min_tilt:
                continue
            # B: the window's plane most tilted from A (the own one among them)
            jb = i
            low = ax * nx + ay * ny + az * nz
            for w in range(n_planes):
                j = planes[w]
                d = ax * normals[j, 0] + ay * normals[j, 1] + az * normals[j, 2]
                if d < low:
                    low = d
                    jb = j
            if jb == i or low > cos_sides:
                continue
            bx, by, bz = normals[jb, 0], normals[jb, 1], normals[jb, 2]
            to_a = _angle(nx, ny, nz, ax, ay, az)
            to_b = _angle(nx, ny, nz, bx, by, bz)
            sides = _angle(ax, ay, az, bx, by, bz)
            # a plane that scatters beyond the noise was fitted across two surfaces: its tilt
            # need not lie between the sides' (a window whose points crowd along the crease
            # leaves the plane free to turn about it), and a grazing side is too sparse to be
            # confirmed by other planes
            scattered = scatter > 0.0 and sigma[i] > scatter * noise[i]
            if (to_a + to_b > sides + slack and not scattered) or min(to_a, to_b) < min_tilt:
                continue
            # A and B must be sides, not single noisy fits: other planes of the window agree
            # with each (a grazing wall's most tilted plane is an outlier)
            agree_a = 0
            agree_b = 0
            for w in range(n_planes):
                j = planes[w]
                if j == ja or j == jb:
                    continue
                mx, my, mz = normals[j, 0], normals[j, 1], normals[j, 2]
                if mx * ax + my * ay + mz * az >= cos_agree:
                    agree_a += 1
                if mx * bx + my * by + mz * bz >= cos_agree:
                    agree_b += 1
            if (agree_a < min_agree or agree_b < min_agree) and not scattered:
                continue
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            da = abs(ax * px + ay * py + az * pz - offsets[ja])
            db = abs(bx * px + by * py + bz * pz - offsets[jb])
            # on one side and off the other: on a noisy flat stretch (a grazing wall) planes
            # 30 degrees apart occur in a window too, but both pass through the point
            tol = sigmas * noise[i]
            if min(da, db) <= tol < max(da, db):
                out[i] = ja if da <= db else jb
