"""Corners: planes fitted across a crease re-selected, planes borrowed along the mesh, edges
that cut a corner split at the crease of their end planes."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .. import denoise as dn
from .options import (BORROW_PASSES, COVER_SIGMAS, CREASE_MAX_REACH, CREASE_MIN_DEG, CREASE_MIN_PIECE,
                      JUMP_SIGMAS, RESELECT_AGREE_DEG, RESELECT_MIN_DEG, RESELECT_REACH, RESELECT_SIGMAS)

#: :func:`crease_side_planes`: a candidate plane whose scatter is at most this many times the
#: station's noise may replace a tilted own plane that scatters less (see there).
RESELECT_NOISE_SCATTER = 1.5


def crease_side_planes(points, fit: dn.StationFit, image, *, wrap: bool = False,
                       reach=RESELECT_REACH, sigmas: float = RESELECT_SIGMAS,
                       min_angle_deg: float = RESELECT_MIN_DEG, agree_deg: float = RESELECT_AGREE_DEG):
    """Replace the planes fitted across a crease by the plane of the side each point is on.

    A point up to two pixels from a concave corner has the corner in its 5 x 5 window, and its
    robust fit often settles on a plane tilted 20-35 degrees between the two sides, close to
    perpendicular to the beam, with a scatter near the noise (the near-corner points agree with
    it): the crease test of :func:`split_crease_edges` then sees two similar planes and leaves
    the chamfer (the demo's worst triangles, 60-80 mm off). Points a few pixels further along a
    row or a column have windows on one side only. Each fitted point therefore looks at the
    fitted planes ``reach`` pixels away in the four image directions and takes, of those it lies
    within ``sigmas`` of its noise and that are tilted from its own by more than
    ``min_angle_deg``, the one with the smallest fit scatter, when that scatter is below its
    own or at most :data:`RESELECT_NOISE_SCATTER` times the noise (a flat wall's neighbours
    agree with it and change nothing). A candidate counts only
    when the point two pixels further out has a plane within ``agree_deg`` of it: a plane
    fitted across the crease has no such neighbour (without this check a point beside the
    band took a tilted plane from inside it), and a point keeps its plane when one of those
    whole-side candidates agrees with it.

    Parameters
    ----------
    points : (k, 3) float64
        The station's (denoised) points.
    fit : StationFit
        Of those points.
    image : (rows, cols) int32
        Point index per pixel, -1 where empty.

    Returns
    -------
    normals : (k, 3) float64
        Own or re-selected plane normal (zero where none was fitted).
    source : (k,) int64
        Index of the point whose plane it is (itself where unchanged); the plane passes through
        that point.
    """
    points = np.asarray(points, np.float64)
    normals = fit.normals.astype(np.float64)
    k = len(points)
    source = np.arange(k, dtype=np.int64)
    if k == 0:
        return normals, source
    have = image >= 0
    r_of = np.empty(k, np.int64)
    c_of = np.empty(k, np.int64)
    rr, cc = np.nonzero(have)
    r_of[image[rr, cc]] = rr
    c_of[image[rr, cc]] = cc
    fitted = fit.fitted
    sigma = fit.sigma.astype(np.float64)
    noise = fit.noise.astype(np.float64)
    offsets = fit.offsets
    me = np.flatnonzero(fitted)
    best = source.copy()
    # a candidate must scatter less than the own plane, or at most RESELECT_NOISE_SCATTER times
    # the noise: a plane fitted across the crease where one side is seen grazing can scatter
    # below the noise (the window's points crowd along the crease line), and the side's planes
    # a few pixels away, at the noise, were refused (300 k demo: triangles over 50 mm 34 -> 29,
    # RMS 3.674 -> 3.649 mm, p95 7.63 -> 7.58 mm, complete 34.48 -> 34.50 %)
    best_sigma = np.maximum(sigma, RESELECT_NOISE_SCATTER * noise)
    cos_min = math.cos(math.radians(min_angle_deg))
    cos_agree = math.cos(math.radians(agree_deg))
    side = np.zeros(k, bool)

    _reselect_kernel(np.ascontiguousarray(image, np.int32), r_of, c_of, me,
                     np.ascontiguousarray(points, np.float64), np.ascontiguousarray(normals),
                     np.ascontiguousarray(offsets, np.float64), sigma, noise,
                     np.ascontiguousarray(fitted, np.bool_), np.asarray(reach, np.int64), bool(wrap),
                     float(sigmas), cos_min, cos_agree, best, best_sigma, side)
    moved = (best != source) & ~side
    best[~moved] = source[~moved]
    normals[moved] = normals[best[moved]]
    return normals, best


@njit(cache=True, inline="always")
def _fitted_along(image, fitted, r, c, wrap):
    """The fitted point at pixel (r, c) (columns wrapped round when ``wrap``), or -1."""
    rows, cols = image.shape
    if r < 0 or r >= rows:
        return -1
    if wrap:
        c = c % cols
    elif c < 0 or c >= cols:
        return -1
    j = image[r, c]
    if j < 0 or not fitted[j]:
        return -1
    return j


@njit(cache=True, parallel=True)
def _reselect_kernel(image, r_of, c_of, me, points, normals, offsets, sigma, noise, fitted, reach, wrap,
                     sigmas, cos_min, cos_agree, best, best_sigma, side):
    """The candidate search of :func:`crease_side_planes` for the fitted points ``me``: fills
    ``best``, ``best_sigma`` and ``side`` (k,) in place (a numpy pass per reach and direction
    took 5.6 of the 300 k demo's 24.6 s)."""
    for t in prange(len(me)):
        q = me[t]
        for d in reach:
            for k in range(4):
                sr = 1 if k == 0 else (-1 if k == 1 else 0)
                sc = 1 if k == 2 else (-1 if k == 3 else 0)
                j = _fitted_along(image, fitted, r_of[q] + sr * d, c_of[q] + sc * d, wrap)
                # the candidate's plane must be that of a whole side: the point two pixels
                # further out agrees with it (a plane fitted across the crease does not)
                j2 = _fitted_along(image, fitted, r_of[q] + sr * (d + 2), c_of[q] + sc * (d + 2), wrap)
                if j < 0 or j2 < 0:
                    continue
                if (normals[j, 0] * normals[j2, 0] + normals[j, 1] * normals[j2, 1]
                        + normals[j, 2] * normals[j2, 2]) < cos_agree:
                    continue
                dist = abs(normals[j, 0] * points[q, 0] + normals[j, 1] * points[q, 1]
                           + normals[j, 2] * points[q, 2] - offsets[j])
                cos_own = (normals[j, 0] * normals[q, 0] + normals[j, 1] * normals[q, 1]
                           + normals[j, 2] * normals[q, 2])
                # the own plane agrees with a whole side's: it is one (keep it)
                if cos_own >= cos_agree:
                    side[q] = True
                if cos_own < cos_min and dist <= sigmas * noise[q] and sigma[j] < best_sigma[q]:
                    best[q] = j
                    best_sigma[q] = sigma[j]


def borrow_planes(positions, triangles, normals, noise, *, sigmas: float = COVER_SIGMAS,
                  passes: int = BORROW_PASSES, anchors=None):
    """Give vertices without a fitted plane the plane of a mesh neighbour they lie on.

    A point within two pixels of a corner often has no trusted plane (its window holds both
    sides), yet it lies on one of them. Each such vertex takes, of its neighbours' planes
    (through the neighbour, along its normal), the one it is closest to, if within ``sigmas``
    noise sigmas; ``passes`` rounds let planes spread that many edges.

    Parameters
    ----------
    positions : (n, 3) float64, triangles : (m, 3) int
    normals : (n, 3) float
        Zero rows where no plane was fitted.
    noise : (n,) float
    anchors : (n, 3) float, optional
        A point on each vertex's own plane (default: the vertex).

    Returns
    -------
    normals : (n, 3) float64
        A copy, with borrowed normals filled in; the plane of vertex ``i`` is the plane with that
        normal through ``anchors[i]``.
    anchors : (n, 3) float64
        A point on each vertex's plane (the vertex itself where it had one).
    """
    positions = np.asarray(positions, np.float64)
    # int32 half-edge ends where they fit: the 6 m of them were the 4 M fusion's peak memory
    # (borrow_planes 3.3 GB against 2.3 GB before it); the planes borrowed are the same
    index_type = np.int32 if len(positions) < 2 ** 31 else np.int64
    triangles = np.asarray(triangles).reshape(-1, 3).astype(index_type, copy=False)
    normals = np.array(normals, np.float64)
    noise = np.asarray(noise, np.float64)
    anchors = positions.copy() if anchors is None else np.array(anchors, np.float64)
    if len(triangles) == 0:
        return normals, anchors
    rolled = np.roll(triangles, -1, axis=1).ravel()
    a = np.concatenate([triangles.ravel(), rolled])
    b = np.concatenate([rolled, triangles.ravel()])
    del rolled
    for _ in range(int(passes)):
        has = np.abs(normals).sum(1) > 0
        # a vertex with a plane keeps it: only edges from the planeless ones are looked at again
        # (every pass went over all 6 m half-edges)
        open_ = ~has[a]
        a, b = a[open_], b[open_]
        pick = has[b]
        if not pick.any():
            break
        qa, qb = a[pick], b[pick]
        resid = np.abs(np.einsum("ij,ij->i", normals[qb], positions[qa] - anchors[qb]))
        good = resid <= sigmas * np.maximum(noise[qa], 1e-12)
        qa, qb, resid = qa[good], qb[good], resid[good]
        if len(qa) == 0:
            break
        order = np.lexsort((resid, qa))
        first = np.r_[True, qa[order][1:] != qa[order][:-1]]
        take_a, take_b = qa[order][first], qb[order][first]
        normals[take_a] = normals[take_b]
        anchors[take_a] = anchors[take_b]
    return normals, anchors


def split_crease_edges(positions, triangles, normals, noise, *, anchors=None,
                       min_angle_deg: float = CREASE_MIN_DEG, sigmas: float = JUMP_SIGMAS,
                       max_reach: float = CREASE_MAX_REACH, propagate: bool = True):
    """Split the edges that cut a corner at the crease of their end points' fitted planes.

    A mesh whose vertices are measured points chamfers every corner: an edge from a wall to
    the ceiling runs up to half its length inside the room, and a triangle on it is off the
    surface by up to a quarter of an edge (8 cm at 17 m on the demo scan, the mesh's worst error).
    Each end of such an edge lies on a fitted plane the other end is far from; the corner itself
    is on both planes. The edge is split at the point of the planes' intersection line nearest
    the edge's midpoint, and every triangle on a split edge is cut into two to four (the usual
    red-green patterns), so both sides end on the crease.

    A triangle with corners on both sides has two edges across the crease. Where only one of
    them passed the test (the third corner's own plane is missing, or tilted near the crease),
    the triangle was cut in two and one half still chamfered the corner. With ``propagate``,
    when the third corner lies on the plane of one end of the split edge and off the other's
    (and its own plane, if it has one, is nearer the former), the edge from it to that other
    end is split too, at the crease of the split edge's planes (300 k demo, with each end's own
    error as the tolerance: triangles more than 50 mm off 73 -> 60).

    Parameters
    ----------
    positions : (n, 3) float64
    triangles : (m, 3) int
        Counter-clockwise.
    normals : (n, 3) float
        Fitted plane normal per vertex (unit; zero where none was fitted).
    noise : (n,) float
        Position error of each vertex along its normal (the test's tolerance is ``sigmas``
        times it).
    anchors : (n, 3) float, optional
        A point on each vertex's plane (default: the vertex; see :func:`borrow_planes`).
    propagate : bool
        Also split the second crossing edge of a triangle cut once (see above).

    Returns
    -------
    positions : (n + s, 3) float64
        The inputs, then the ``s`` crease points.
    triangles : (m', 3) int32
        Same orientation.
    parent : (s,) int64
        For each crease point, the edge end it takes its attributes from (the nearer end).
    """
    positions = np.asarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    normals = np.asarray(normals, np.float64)
    noise = np.asarray(noise, np.float64)
    n = len(positions)
    empty = (positions, triangles.astype(np.int32), np.zeros(0, np.int64))
    if len(triangles) == 0:
        return empty
    anchors = positions if anchors is None else np.asarray(anchors, np.float64)
    # a loose first pass per half-edge (a numba loop, no (3m, 3) temporaries) keeps the few
    # edges that may cut a corner; the exact test below then runs on those only. At 4 M points
    # sorting every edge and testing it took 19.6 s of a 130 s fusion.
    maybe = _crease_candidates(triangles, np.ascontiguousarray(positions),
                               np.ascontiguousarray(normals), np.ascontiguousarray(anchors),
                               np.ascontiguousarray(noise), float(sigmas),
                               math.cos(math.radians(min_angle_deg)))
    a = triangles.ravel()
    b = np.roll(triangles, -1, axis=1).ravel()
    pick = np.flatnonzero(maybe.ravel())
    lo, hi = np.minimum(a[pick], b[pick]), np.maximum(a[pick], b[pick])
    codes = np.unique(lo * n + hi)
    u, v = codes // n, codes % n
    nu, nv = normals[u], normals[v]
    has = (np.abs(nu).sum(1) > 0) & (np.abs(nv).sum(1) > 0)
    c = np.einsum("ij,ij->i", nu, nv)
    pu, pv = positions[u], positions[v]
    du = np.einsum("ij,ij->i", nu, anchors[u])
    dv = np.einsum("ij,ij->i", nv, anchors[v])
    off_v = np.abs(np.einsum("ij,ij->i", nu, pv) - du) > sigmas * noise[u]
    off_u = np.abs(np.einsum("ij,ij->i", nv, pu) - dv) > sigmas * noise[v]
    cand = np.flatnonzero(has & off_u & off_v & (np.abs(c) < math.cos(math.radians(min_angle_deg))))
    if len(cand) == 0:
        return empty
    x, along, ok = _crease_points(pu[cand], pv[cand], nu[cand], nv[cand], anchors[u[cand]],
                                  anchors[v[cand]], max_reach)
    cand, x, along = cand[ok], x[ok], along[ok]
    if len(cand) == 0:
        return empty
    # the split edges (sorted codes lo * n + hi), their crease points and parents
    split_codes = codes[cand]
    parent = np.where(along <= 0.5, u[cand], v[cand])

    def crease_of_half_edges(sorted_codes):
        """(m, 3) int64: index into sorted_codes of half-edge (c_k, c_k+1)'s split, or -1."""
        # only half-edges with both ends on split edges can be one: codes and look-ups for
        # those alone (for all 3 m the (3 m,) int64 temporaries made the 4 M fusion's peak)
        ends = np.zeros(n, bool)
        ends[sorted_codes // n] = True
        ends[sorted_codes % n] = True
        near = np.flatnonzero(ends[a] & ends[b])
        edge_codes = np.minimum(a[near], b[near]) * n + np.maximum(a[near], b[near])
        at = np.minimum(np.searchsorted(sorted_codes, edge_codes), len(sorted_codes) - 1)
        out = np.full(len(a), -1, np.int64)
        out[near] = np.where(sorted_codes[at] == edge_codes, at, -1)
        return out.reshape(-1, 3)

    if propagate:
        more = _second_crossings(triangles, crease_of_half_edges(split_codes), positions, normals,
                                 anchors, noise, sigmas, max_reach)
        code2, x2, parent2 = more
        fresh = ~np.isin(code2, split_codes)
        if fresh.any():
            merged = np.concatenate([split_codes, code2[fresh]])
            order = np.argsort(merged, kind="stable")
            split_codes = merged[order]
            x = np.concatenate([x, x2[fresh]])[order]
            parent = np.concatenate([parent, parent2[fresh]])[order]
    # crease vertex on edge k = (c_k, c_k+1), or -1
    sx = crease_of_half_edges(split_codes)
    sx = np.where(sx >= 0, sx + n, -1)
    count = (sx >= 0).sum(axis=1)
    rows = np.arange(len(triangles))
    out = [triangles[count == 0]]

    def rolled(sel, k):
        """Corners and crease points of the triangles ``sel`` rotated so edge k comes first."""
        idx = (k[:, None] + np.arange(3)) % 3
        return (np.take_along_axis(triangles[sel], idx, axis=1),
                np.take_along_axis(sx[sel], idx, axis=1))

    one = rows[count == 1]
    if len(one):
        cs, xs = rolled(one, np.argmax(sx[one] >= 0, axis=1))
        out += [np.column_stack([cs[:, 0], xs[:, 0], cs[:, 2]]),
                np.column_stack([xs[:, 0], cs[:, 1], cs[:, 2]])]
    two = rows[count == 2]
    if len(two):
        # the unsplit edge first: edges 1 (c1 c2) and 2 (c2 c0) carry x1 and x2
        cs, xs = rolled(two, np.argmin(sx[two] >= 0, axis=1))
        out += [np.column_stack([xs[:, 1], cs[:, 2], xs[:, 2]]),
                np.column_stack([cs[:, 0], cs[:, 1], xs[:, 1]]),
                np.column_stack([cs[:, 0], xs[:, 1], xs[:, 2]])]
    three = rows[count == 3]
    if len(three):
        cs, xs = triangles[three], sx[three]
        out += [np.column_stack([cs[:, 0], xs[:, 0], xs[:, 2]]),
                np.column_stack([xs[:, 0], cs[:, 1], xs[:, 1]]),
                np.column_stack([xs[:, 2], xs[:, 1], cs[:, 2]]),
                np.column_stack([xs[:, 0], xs[:, 1], xs[:, 2]])]
    return (np.concatenate([positions, x]), np.concatenate(out).astype(np.int32), parent)


def _crease_points(pu, pv, nu, nv, au, av, max_reach):
    """Crease points of edges (pu, pv) (e, 3) between the planes (nu through au, nv through av).

    Returns x (e, 3), the point of the planes' intersection line nearest each edge's midpoint,
    along (e,) its projection onto the edge (0 at pu, 1 at pv), and ok (e,): it lies within
    ``max_reach`` edge lengths of the midpoint, projects onto the edge and is at least
    :data:`CREASE_MIN_PIECE` edge lengths from either end.
    """
    # x = m + s nu + t nv with [1 c; c 1] [s t] = [du - nu.m, dv - nv.m]
    c = np.einsum("ij,ij->i", nu, nv)
    m = 0.5 * (pu + pv)
    r1 = np.einsum("ij,ij->i", nu, au) - np.einsum("ij,ij->i", nu, m)
    r2 = np.einsum("ij,ij->i", nv, av) - np.einsum("ij,ij->i", nv, m)
    det = 1.0 - c * c
    s = (r1 - c * r2) / det
    t = (r2 - c * r1) / det
    x = m + s[:, None] * nu + t[:, None] * nv
    e = pv - pu
    length2 = np.einsum("ij,ij->i", e, e)
    along = np.einsum("ij,ij->i", x - pu, e) / np.maximum(length2, 1e-300)
    reach2 = np.einsum("ij,ij->i", x - m, x - m)
    # the pieces must not be degenerate, but the projection onto the edge may lie near an end:
    # where one side is seen grazing, an edge runs from a point a few cm below the crease to
    # one far out on the grazing side, so the crease projects onto its first 3 % (300 k demo:
    # with the projection held to the inner 90 % as before, triangles over 50 mm 60 -> 41)
    piece2 = np.minimum(np.einsum("ij,ij->i", x - pu, x - pu), np.einsum("ij,ij->i", x - pv, x - pv))
    ok = ((reach2 <= max_reach ** 2 * length2) & (along > 0.0) & (along < 1.0)
          & (piece2 >= CREASE_MIN_PIECE ** 2 * length2) & np.isfinite(x).all(1))
    return x, along, ok


def _second_crossings(triangles, crease, positions, normals, anchors, noise, sigmas, max_reach):
    """The second edge across the crease of each triangle with one split edge (c0, c1).

    When the third corner c2 lies on c1's plane within ``sigmas`` of c0's error and off c0's,
    edge (c2, c0) crosses the crease too (and (c1, c2) in the mirror case); it is split at the
    crease of c0's and c1's planes. Returns the edges' codes lo * n + hi (unique, sorted), their
    crease points (e, 3) and parents (e,) (the nearer end).
    """
    n = len(positions)
    none = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))
    one = np.flatnonzero((crease >= 0).sum(axis=1) == 1)
    if len(one) == 0:
        return none
    k = np.argmax(crease[one] >= 0, axis=1)
    cs = np.take_along_axis(triangles[one], (k[:, None] + np.arange(3)) % 3, axis=1)
    c0, c1, c2 = cs[:, 0], cs[:, 1], cs[:, 2]
    d0 = np.abs(np.einsum("ij,ij->i", normals[c0], positions[c2] - anchors[c0]))
    d1 = np.abs(np.einsum("ij,ij->i", normals[c1], positions[c2] - anchors[c1]))
    # c2's own plane, where it has one, must be nearer the side's it lies on: on a smoothly
    # curved surface (the bunny) a third corner between the two planes is no side (bun.conf,
    # one-sided borders: double layers 0.90 -> 1.05 % without this check, 0.90 % with it)
    n2 = normals[c2]
    own = np.abs(n2).sum(axis=1) > 0
    to0 = np.abs(np.einsum("ij,ij->i", n2, normals[c0]))
    to1 = np.abs(np.einsum("ij,ij->i", n2, normals[c1]))
    beside1 = (d0 > sigmas * noise[c0]) & (d1 <= sigmas * noise[c1]) & (~own | (to1 > to0))  # (c2, c0) crosses
    beside0 = (d1 > sigmas * noise[c1]) & (d0 <= sigmas * noise[c0]) & (~own | (to0 > to1))  # (c1, c2) crosses
    eu = np.concatenate([c2[beside1], c1[beside0]])
    ev = np.concatenate([c0[beside1], c2[beside0]])
    pa = np.concatenate([c0[beside1], c0[beside0]])
    pb = np.concatenate([c1[beside1], c1[beside0]])
    if len(eu) == 0:
        return none
    x, along, ok = _crease_points(positions[eu], positions[ev], normals[pa], normals[pb],
                                  anchors[pa], anchors[pb], max_reach)
    eu, ev, x, along = eu[ok], ev[ok], x[ok], along[ok]
    codes, first = np.unique(np.minimum(eu, ev) * n + np.maximum(eu, ev), return_index=True)
    return codes, x[first], np.where(along[first] <= 0.5, eu[first], ev[first])


@njit(cache=True)
def _crease_candidates(triangles, positions, normals, anchors, noise, sigmas, cos_min):
    """(m, 3) bool: half-edge (c_k, c_k+1) may pass :func:`split_crease_edges`' test.

    The same test with a relative margin of 1e-6, so rounding differences to the exact numpy
    test there can only add candidates, never lose one.
    """
    m = len(triangles)
    out = np.zeros((m, 3), np.bool_)
    for t in range(m):
        for k in range(3):
            u = triangles[t, k]
            v = triangles[t, (k + 1) % 3]
            if (normals[u, 0] == 0.0 and normals[u, 1] == 0.0 and normals[u, 2] == 0.0) or \
                    (normals[v, 0] == 0.0 and normals[v, 1] == 0.0 and normals[v, 2] == 0.0):
                continue
            c = normals[u, 0] * normals[v, 0] + normals[u, 1] * normals[v, 1] + normals[u, 2] * normals[v, 2]
            if abs(c) >= cos_min + 1e-6:
                continue
            off_v = abs(normals[u, 0] * (positions[v, 0] - anchors[u, 0])
                        + normals[u, 1] * (positions[v, 1] - anchors[u, 1])
                        + normals[u, 2] * (positions[v, 2] - anchors[u, 2]))
            off_u = abs(normals[v, 0] * (positions[u, 0] - anchors[v, 0])
                        + normals[v, 1] * (positions[u, 1] - anchors[v, 1])
                        + normals[v, 2] * (positions[u, 2] - anchors[v, 2]))
            slack_u = 1e-6 * (1.0 + abs(positions[v, 0]) + abs(positions[v, 1]) + abs(positions[v, 2])
                              + abs(anchors[u, 0]) + abs(anchors[u, 1]) + abs(anchors[u, 2]))
            slack_v = 1e-6 * (1.0 + abs(positions[u, 0]) + abs(positions[u, 1]) + abs(positions[u, 2])
                              + abs(anchors[v, 0]) + abs(anchors[v, 1]) + abs(anchors[v, 2]))
            if off_v > sigmas * noise[u] - slack_u and off_u > sigmas * noise[v] - slack_v:
                out[t, k] = True
    return out
