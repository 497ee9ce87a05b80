"""Legality of a collapse: which endpoint may go (:func:`_roles`), the checks against the live
mesh (:func:`_collapse_turn`: link condition, duplicate faces, flips, the error bound, non-manifold
edges) and the span error of the faces a collapse leaves (:func:`_span_error`)."""

from __future__ import annotations

import math

import numpy as np

from ..quadric import njit, quadric_error
from .options import INF as _INF, P_MAX_ERR2, P_MIN_COS, REJECTED as _REJECTED
from .topology import _has, _normal, _ring, _shared


@njit(cache=True, error_model="numpy", inline="always")
def _roles(a, b, shared, locked, bnd, keep_boundary):
    """Which endpoint may go: 0 neither, 1 either (free placement), 2 only ``a``, 3 only ``b``.
    Inlined into its callers (it runs for every edge costed)."""
    if shared == 0 or shared > 2:
        return 0
    on_border = shared == 1
    if bnd[a] and bnd[b] and not on_border:
        return 0  # interior edge between two border vertices: collapsing it pinches the surface
    ma = not locked[a]
    mb = not locked[b]
    if keep_boundary:
        # a border vertex may only travel along the border (for Melax and random it lands on
        # its border neighbour, so the border keeps its own vertices)
        if bnd[a] and not on_border:
            ma = False
        if bnd[b] and not on_border:
            mb = False
    if ma and mb:
        return 1
    if ma:
        return 2
    if mb:
        return 3
    return 0


@njit(cache=True, error_model="numpy")
def _face_with(v, a, b, without, T, tdead, R, tstart, tcount):
    """True when a live face of ``v`` holds ``a`` and ``b`` but not ``without``."""
    for i in range(tstart[v], tstart[v] + tcount[v]):
        t = R[i]
        if not tdead[t] and not _has(T, t, without) and _has(T, t, a) and _has(T, t, b):
            return True
    return False


@njit(cache=True, error_model="numpy")
def _duplicate_after(r, k, T, tdead, R, tstart, tcount):
    """True when merging ``r`` into ``k`` would make a face of ``r`` a copy of one of ``k``
    (every pair of their faces off the edge compared)."""
    for i in range(tstart[r], tstart[r] + tcount[r]):
        t = R[i]
        if tdead[t] or _has(T, t, k):
            continue
        # int64 throughout: one signature of _face_with (see heap._fill_heap)
        a = np.int64(-1)
        b = np.int64(-1)
        for c in range(3):
            if T[t, c] != r:
                if a < 0:
                    a = np.int64(T[t, c])
                else:
                    b = np.int64(T[t, c])
        if _face_with(k, a, b, r, T, tdead, R, tstart, tcount):
            return True
    return False


@njit(cache=True, error_model="numpy")
def _collapse_turn(r, k, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount, mark2, stamp2,
                   buf, buf2, mark, stamp, params, qbuf):
    """Checks a collapse of ``r`` into ``k`` placed at (px, py, pz) against the current mesh.

    ``params`` (see :mod:`.options`) gives the cosine of the largest turn of a face and the
    squared error bound. Returns ``_REJECTED`` when it may not be made, else the smallest cosine
    between a face's normal before and after it, over the faces that stay (1.0: nothing
    turns)."""
    min_cos, max_err2 = params[P_MIN_COS], params[P_MAX_ERR2]
    shared = _shared(r, k, T, tdead, R, tstart, tcount)
    if shared == 0 or shared > 2:
        return _REJECTED
    # a face that goes may not take one from a non-manifold edge: both ends of the edge are
    # locked, so a collapse of a free neighbour into one of them is legal by roles alone
    for i in range(tstart[r], tstart[r] + tcount[r]):
        t = R[i]
        if tdead[t] or not _has(T, t, k):
            continue
        for j in range(3):
            c = T[t, j]
            if c != r and c != k and (_shared(k, c, T, tdead, R, tstart, tcount) > 2
                                      or _shared(r, c, T, tdead, R, tstart, tcount) > 2):
                return _REJECTED
    if max_err2 < _INF:
        for j in range(10):
            qbuf[j] = Q[r, j] + Q[k, j]
        w = W[r] + W[k]
        if w > 0.0 and quadric_error(qbuf, px, py, pz) > max_err2 * w:
            return _REJECTED
    # link condition: common neighbours of r and k are exactly the faces' opposite vertices
    nr = _ring(r, T, tdead, R, tstart, tcount, mark, stamp, buf)
    for i in range(nr):
        mark2[buf[i]] = stamp2
    nk = _ring(k, T, tdead, R, tstart, tcount, mark, stamp + 1, buf2)
    common = 0
    for i in range(nk):
        if mark2[buf2[i]] == stamp2:
            common += 1
    if common != shared:
        return _REJECTED
    if shared == 1:
        # a border face whose other two edges are border too is a lone triangle (or the tip of
        # a strip): collapsing it would delete the last face there
        c = -1
        for i in range(tstart[r], tstart[r] + tcount[r]):
            t = R[i]
            if not tdead[t] and _has(T, t, k):
                for j in range(3):
                    if T[t, j] != r and T[t, j] != k:
                        c = T[t, j]
        if (_shared(r, c, T, tdead, R, tstart, tcount) == 1
                and _shared(k, c, T, tdead, R, tstart, tcount) == 1):
            return _REJECTED
    # no two faces may end on the same vertices (a tetrahedron collapsing onto itself). A face
    # (r, a, b) turns into a copy of a face (k, a, b) only if a and b are both common
    # neighbours of r and k; after the link condition those are exactly the opposite corners
    # c1, c2 of the faces on the edge, so with one face on the edge (one common neighbour)
    # there is nothing to check, and with two only the faces (r, c1, c2) and (k, c1, c2)
    if shared == 2:
        c1 = np.int64(-1)  # int64 throughout: one signature of _face_with
        c2 = np.int64(-1)
        for i in range(tstart[r], tstart[r] + tcount[r]):
            t = R[i]
            if not tdead[t] and _has(T, t, k):
                for j in range(3):
                    c = np.int64(T[t, j])
                    if c != r and c != k:
                        if c1 < 0:
                            c1 = c
                        else:
                            c2 = c
        if c1 == c2:
            # the two faces on the edge share their third corner too (a doubled face):
            # every face pair is checked
            if _duplicate_after(r, k, T, tdead, R, tstart, tcount):
                return _REJECTED
        elif (_face_with(r, c1, c2, k, T, tdead, R, tstart, tcount)
              and _face_with(k, c1, c2, r, T, tdead, R, tstart, tcount)):
            return _REJECTED
    # no face around either end may flip, fold over or collapse to zero area
    worst = 1.0
    for d in range(2):
        v = r if d == 0 else k
        other = k if d == 0 else r
        for i in range(tstart[v], tstart[v] + tcount[v]):
            t = R[i]
            if tdead[t] or _has(T, t, other):
                continue
            ox, oy, oz = _normal(P, T, t, -1, 0.0, 0.0, 0.0)
            nx, ny, nz = _normal(P, T, t, v, px, py, pz)
            ol = math.sqrt(ox * ox + oy * oy + oz * oz)
            nl = math.sqrt(nx * nx + ny * ny + nz * nz)
            if ol == 0.0:
                continue  # was already degenerate: any placement is no worse
            if nl <= 1e-7 * ol:
                return _REJECTED
            if ox * nx + oy * ny + oz * nz < min_cos * ol * nl:
                return _REJECTED
            # and never face away from the input face this row started as: small turns
            # must not add up to a flip over many collapses
            if nx * N0[t, 0] + ny * N0[t, 1] + nz * N0[t, 2] <= 0.0:
                return _REJECTED
            turn = (ox * nx + oy * ny + oz * nz) / math.sqrt((ox * ox + oy * oy + oz * oz)
                                                             * (nx * nx + ny * ny + nz * nz))
            if turn < worst:
                worst = turn
    return worst


@njit(cache=True, error_model="numpy")
def _span_error(r, k, px, py, pz, P, Q, W, T, tdead, R, tstart, tcount, qbuf):
    """How far the faces a collapse leaves behind stray from the surface between their corners.

    A vertex quadric only measures the vertices: a face whose corners all sit on their own
    planes may still span empty space (across a hole that is not a mesh border, or cutting
    the corner between a floor and a wall), and on a scan at 1 % those faces carried almost
    all of the error. For every edge (p, j) of a face around the collapse, this is the quadric
    error of its midpoint under ``Q_r + Q_k + Q_j`` beyond what the two ends cost on their own:
    about zero along a surface, large where the edge cuts through the air. Returns the
    largest over the ring.
    """
    worst = 0.0
    for d in range(2):
        v = r if d == 0 else k
        other = k if d == 0 else r
        for i in range(tstart[v], tstart[v] + tcount[v]):
            t = R[i]
            if tdead[t] or _has(T, t, other):
                continue
            for c in range(3):
                j = T[t, c]
                if j == v:
                    continue
                for x in range(10):
                    qbuf[x] = Q[r, x] + Q[k, x]
                ends = quadric_error(qbuf, px, py, pz)
                ends += quadric_error(Q[j], P[j, 0], P[j, 1], P[j, 2])
                for x in range(10):
                    qbuf[x] += Q[j, x]
                mid = quadric_error(qbuf, 0.5 * (px + P[j, 0]), 0.5 * (py + P[j, 1]),
                                    0.5 * (pz + P[j, 2]))
                # below rounding (a flat part) it is zero: noise there would reorder the many
                # collapses that cost exactly nothing
                excess = mid - ends - 1e-12 * (W[r] + W[k] + W[j])
                if excess > worst:
                    worst = excess
    return worst
