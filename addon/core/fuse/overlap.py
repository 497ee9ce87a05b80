"""Overlap between stations: the confidence of a measurement and whether another station's
fitted plane covers a point (range-image look-up or nearest sample)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..denoise import _window


def confidence(points: np.ndarray, normals: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(k,) float64 ``cos(incidence) / range^2`` of each measurement (0 where no normal)."""
    beams = np.asarray(points, np.float64) - np.asarray(origin, np.float64)
    r2 = np.einsum("ij,ij->i", beams, beams)
    cos = np.abs(np.einsum("ij,ij->i", beams, normals)) / np.sqrt(np.maximum(r2, 1e-300))
    return np.where(r2 > 0, cos / np.maximum(r2, 1e-300), 0.0)


@njit(cache=True, parallel=True)
def _cover_kernel(points, normals, sigma, weight, origin, rotation, a0, step_az, e0, step_el, wrap,
                  image, b_points, b_normals, b_offsets, b_sigma, b_weight, b_fitted, cover_sigmas,
                  cos_normal, out_weight, out_distance, out_index):
    """For every query point the best covering measurement of station B (see the module).

    ``out_weight`` (q,): B's confidence there (0: not covered); ``out_distance`` (q,): signed
    distance of the query to B's plane (positive towards B's scanner); ``out_index`` (q,): the
    covering point of B whose plane passes nearest to the query (its index into ``b_points``;
    near a crease both sides' planes may cover it), -1 where not covered.
    """
    n = len(points)
    # chunks of queries share the window buffers (an allocation per query cost more than the look-up)
    for chunk in prange((n + 1023) // 1024):
        found = np.empty(9, np.int64)
        slots = np.empty(9, np.int64)
        for q in range(chunk * 1024, min(n, chunk * 1024 + 1024)):
            out_weight[q] = 0.0
            out_distance[q] = 0.0
            out_index[q] = -1
            if weight[q] <= 0.0:
                continue
            has_normal = (normals[q, 0] != 0.0) or (normals[q, 1] != 0.0) or (normals[q, 2] != 0.0)
            dx = points[q, 0] - origin[0]
            dy = points[q, 1] - origin[1]
            dz = points[q, 2] - origin[2]
            lx = rotation[0, 0] * dx + rotation[1, 0] * dy + rotation[2, 0] * dz
            ly = rotation[0, 1] * dx + rotation[1, 1] * dy + rotation[2, 1] * dz
            lz = rotation[0, 2] * dx + rotation[1, 2] * dy + rotation[2, 2] * dz
            az = math.atan2(ly, lx)
            el = math.atan2(lz, math.sqrt(lx * lx + ly * ly))
            rc = (el - e0) / step_el
            turn = 2.0 * math.pi / abs(step_az)
            cc = (az - a0) / step_az
            cc = cc - turn * math.floor(cc / turn)       # into [0, turn)
            r0 = int(math.floor(rc + 0.5))
            c0 = int(math.floor(cc + 0.5))
            best = 0.0
            best_d = 0.0
            best_j = -1
            nearest = np.inf
            for w in range(_window(image, r0, c0, 1, wrap, found, slots)):
                j = found[w]
                if b_weight[j] <= 0.0 or not b_fitted[j]:
                    continue              # only a fitted plane can cover a point
                if has_normal:
                    cosn = (normals[q, 0] * b_normals[j, 0] + normals[q, 1] * b_normals[j, 1]
                            + normals[q, 2] * b_normals[j, 2])
                    if cosn < cos_normal:
                        continue
                d = (b_normals[j, 0] * points[q, 0] + b_normals[j, 1] * points[q, 1]
                     + b_normals[j, 2] * points[q, 2] - b_offsets[j])
                tol = cover_sigmas * math.sqrt(sigma[q] * sigma[q] + b_sigma[j] * b_sigma[j])
                if abs(d) > tol:
                    continue
                if b_weight[j] > best:
                    best = b_weight[j]
                    best_d = d
                if abs(d) < nearest:
                    nearest = abs(d)
                    best_j = j
            out_weight[q] = best
            out_distance[q] = best_d
            out_index[q] = best_j


def _cover_nearest(pa, na, noise_a, wa, index_b, radius, reach_b, pb, nb, ob, noise_b, wb, fitted_b,
                   cover_sigmas, cos_normal):
    """As :func:`_cover_kernel` for a station B without an angular grid: B's nearest point.

    B covers a point of A when B's nearest measurement lies within ``reach_b`` (B's own point
    spacing there, times :data:`COVER_SPACINGS`, so B has a sample there; searched up to
    ``radius``) and has a fitted plane of the same orientation
    passing within ``cover_sigmas`` combined noise sigmas. Returns (q,) arrays: B's confidence
    there (0 where not covered); the signed distance to B's plane, positive on the side A's
    normal points to; the index (into ``pb``) of B's covering sample, -1 where not covered.
    """
    from ..spatial_grid import nearest_points

    out_w = np.zeros(len(pa))
    out_d = np.zeros(len(pa))
    out_j = np.full(len(pa), -1, np.int64)
    j, dist = nearest_points(index_b, pa, radius)
    q = np.flatnonzero((j >= 0) & (wa > 0))
    j = j[q]
    ok = fitted_b[j] & (wb[j] > 0) & (dist[q] <= reach_b[j])
    na_q = na[q]
    has_normal = np.abs(na_q).sum(axis=1) > 0
    # without an angular grid a station's origin is what its file says (a range image's frame
    # origin, not always a scanner position), so its normals may face the other way: the
    # orientations are compared up to sign and B's distance is returned along A's normal
    cos = np.einsum("ij,ij->i", na_q, nb[j])
    ok &= ~has_normal | (np.abs(cos) >= cos_normal)
    d = (np.einsum("ij,ij->i", nb[j], pa[q]) - ob[j]) * np.where(cos < 0, -1.0, 1.0)
    ok &= np.abs(d) <= cover_sigmas * np.sqrt(noise_a[q] ** 2 + noise_b[j] ** 2)
    out_w[q[ok]] = wb[j[ok]]
    out_d[q[ok]] = d[ok]
    out_j[q[ok]] = j[ok]
    return out_w, out_d, out_j
