"""2D Delaunay triangulation by incremental insertion, on flat arrays.

This is the seed paper's Bowyer-Watson insertion made fast and robust. Points are inserted
one at a time; each new point splits the triangle (or edge) that holds it and the cavity of
triangles whose circumcircle contains it is re-triangulated by Lawson edge flips, which
produce exactly the Bowyer-Watson star of the new point. What makes it fast:

* a spatial insertion order: BRIO rounds (Amenta, Choi & Rote) with a Hilbert curve order
  inside each round, so consecutive points are neighbours;
* point location by a visibility walk that starts from the triangle of the previous point;
* flat preallocated arrays in delaunator's layout (``triangles``, ``halfedges``, a fixed edge
  stack instead of recursion), the sequential loop compiled with numba;
* robust predicates (:mod:`addon.core.predicates`): a floating-point filter with an exact
  expansion fallback, so grids, cocircular and collinear sets and big coordinates work.

Instead of the paper's finite super-triangle (which leaves a wrong hull), the outside of the
hull is covered by *ghost triangles* that share one symbolic vertex at infinity (``-1``), as
in CGAL and Shewchuk's lecture notes. The triangulation is then a closed surface, every
half-edge has a twin during insertion and the hull grows by the same flips as the interior.
The ghost triangle ``(u, v, inf)`` stands for the open half-plane left of ``u -> v``.

Layout: triangle ``t`` has corners ``triangles[3t:3t+3]``, counter-clockwise; half-edge ``e``
runs from ``triangles[e]`` to the next corner of its triangle and ``halfedges[e]`` is its twin.

References
----------
A. Bowyer (1981), D. F. Watson (1981): incremental Delaunay insertion.
C. L. Lawson (1977): edge flips. N. Amenta, S. Choi, G. Rote, "Incremental constructions
con BRIO" (SoCG 2003). O. Devillers, S. Pion, M. Teillaud, "Walking in a triangulation"
(2002). V. Agafonkin, delaunator (flat array layout, ``_legalize``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .predicates import in_circle, orient2d

GHOST = -1              # the vertex at infinity
_CHUNK = 1 << 20        # points per kernel call, so long runs can report progress
_BRIO_MIN_ROUND = 2048  # the first BRIO round holds at least about this many points


@njit(cache=True)
def _next(e):
    return e - e % 3 + (e + 1) % 3


@njit(cache=True)
def _prev(e):
    return e - e % 3 + (e + 2) % 3


@njit(cache=True)
def _link(halfedges, a, b):
    halfedges[a] = b
    halfedges[b] = a


@njit(cache=True)
def _set_triangle(triangles, t3, a, b, c):
    """Triangle ``t3 // 3`` becomes (a, b, c): its corners ``triangles[t3:t3 + 3]``."""
    triangles[t3] = a
    triangles[t3 + 1] = b
    triangles[t3 + 2] = c


# --- insertion order ------------------------------------------------------------------------------

@njit(cache=True)
def _brio_hilbert_keys(points, n_rounds, bits):
    """Sort keys: BRIO round above bit 2 * bits (earlier rounds first), Hilbert index below.

    points : (n, 2) float64. The Hilbert curve has 2**bits cells a side over the bounding
    square. Round membership is a hash of the point index (deterministic: the same input
    gives the same triangulation); the last round holds about half of the points, the one
    before a quarter, and so on.
    """
    n = len(points)
    keys = np.empty(n, np.uint64)
    x0 = x1 = points[0, 0]
    y0 = y1 = points[0, 1]
    for i in range(1, n):       # explicit loops compile faster than column reductions
        x0 = min(x0, points[i, 0])
        x1 = max(x1, points[i, 0])
        y0 = min(y0, points[i, 1])
        y1 = max(y1, points[i, 1])
    span = max(x1 - x0, y1 - y0)
    side = 1 << bits
    scale = (side - 1) / span if span > 0 else 0.0
    for i in range(n):
        x = int((points[i, 0] - x0) * scale)
        y = int((points[i, 1] - y0) * scale)
        # Hilbert index, most significant level first. The classic xy2d rotates the lower
        # bits after each level by swap and/or complement; those commute, so the whole
        # rotation is two flags and the loop has no data-dependent branch (the branchy
        # version cost 2.7 s of 25 s at 12 M points, mostly in mispredictions).
        d = 0
        sw = 0
        cp = 0
        for level in range(bits - 1, -1, -1):
            bx = (x >> level) & 1
            by = (y >> level) & 1
            rx = ((by if sw else bx)) ^ cp
            ry = ((bx if sw else by)) ^ cp
            d = (d << 2) | ((3 * rx) ^ ry)
            flip = 1 - ry
            sw ^= flip
            cp ^= flip & rx
        # splitmix64 hash of i; its trailing zero count is geometric(1/2)
        h = np.uint64(i) + np.uint64(0x9E3779B97F4A7C15)
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h = h ^ (h >> np.uint64(31))
        r = 0
        while r < n_rounds - 1 and (h & np.uint64(1)) == np.uint64(0):
            h >>= np.uint64(1)
            r += 1
        keys[i] = (np.uint64(n_rounds - 1 - r) << np.uint64(2 * bits)) | np.uint64(d)
    return keys


@njit(cache=True)
def _radix_argsort(keys, n_bits):
    """Stable argsort of keys below 2**n_bits, as int32: LSD radix sort, 11 bits a pass.

    Linear time: at 12 M points (30-bit keys, 3 passes) it takes a third of np.argsort's
    comparison sort, and it keeps the preprocessing O(n) like the insertion itself.
    """
    n = len(keys)
    idx = np.arange(n, dtype=np.int32)
    src_k = keys.copy()
    dst_k = np.empty(n, np.uint64)
    dst_i = np.empty(n, np.int32)
    count = np.empty(2049, np.int64)
    shift = 0
    while shift < n_bits:
        count[:] = 0
        sh = np.uint64(shift)
        for i in range(n):
            count[((src_k[i] >> sh) & np.uint64(2047)) + 1] += 1
        for b in range(2048):
            count[b + 1] += count[b]
        for i in range(n):
            key = src_k[i]
            b = (key >> sh) & np.uint64(2047)
            pos = count[b]
            count[b] = pos + 1
            dst_k[pos] = key
            dst_i[pos] = idx[i]
        src_k, dst_k = dst_k, src_k
        idx, dst_i = dst_i, idx
        shift += 11
    return idx


@njit(cache=True)
def _first_triangle(xy):
    """Indices (0, i1, i2) of the first three affinely independent points in order, or -1.

    xy : (2n,) float64, interleaved coordinates.
    """
    n = len(xy) // 2
    i1 = -1
    for i in range(1, n):
        if xy[2 * i] != xy[0] or xy[2 * i + 1] != xy[1]:
            i1 = i
            break
    if i1 < 0:
        return 0, -1, -1
    for i in range(i1 + 1, n):
        if orient2d(xy[0], xy[1], xy[2 * i1], xy[2 * i1 + 1], xy[2 * i], xy[2 * i + 1]) != 0.0:
            return 0, i1, i
    return 0, i1, -1


# --- the insertion kernel -------------------------------------------------------------------------

@njit(cache=True)
def _flip_needed(xy, p0, pr, pl, p1):
    """Is edge pr-pl (seen from the new point p0) illegal against the opposite vertex p1?"""
    if p1 == GHOST:
        return False        # a hull edge of a real triangle stays
    if pr == GHOST:         # ghost (pl, p0, inf): p1 strictly left of pl -> p0 makes pl reflex
        return orient2d(xy[2 * pl], xy[2 * pl + 1], xy[2 * p0], xy[2 * p0 + 1], xy[2 * p1], xy[2 * p1 + 1]) > 0.0
    if pl == GHOST:         # ghost (p0, pr, inf)
        return orient2d(xy[2 * p0], xy[2 * p0 + 1], xy[2 * pr], xy[2 * pr + 1], xy[2 * p1], xy[2 * p1 + 1]) > 0.0
    # strict: cocircular quadrilaterals are left as they are (either diagonal is Delaunay)
    return in_circle(xy[2 * p0], xy[2 * p0 + 1], xy[2 * pr], xy[2 * pr + 1], xy[2 * pl], xy[2 * pl + 1], xy[2 * p1], xy[2 * p1 + 1]) > 0.0


@njit(cache=True)
def _legalize(xy, triangles, halfedges, stack, a):
    """Flip edges around the new point until all are locally Delaunay.

    ::

               pl                    pl
              /||\\                  /  \\
           al/ || \\bl            al/    \\a
            /  ||  \\              /      \\
           /  a||b  \\    flip    /___ar___\\
         p0\\   ||   /p1   =>   p0\\---bl---/p1
            \\  ||  /              \\      /
           ar\\ || /br             b\\    /br
              \\||/                  \\  /
               pr                    pr

    p0 is the inserted point; every edge on the stack is opposite p0 in its triangle.
    Returns the (possibly grown) stack.
    """
    top = 0
    stack[0] = a
    top = 1
    while top > 0:
        top -= 1
        a = stack[top]
        b = halfedges[a]
        ar = _prev(a)
        al = _next(a)
        br = _next(b)
        bl = _prev(b)
        p0 = triangles[ar]
        pr = triangles[a]
        pl = triangles[al]
        p1 = triangles[bl]
        if not _flip_needed(xy, p0, pr, pl, p1):
            continue
        triangles[a] = p1
        triangles[b] = p0
        hbl = halfedges[bl]
        har = halfedges[ar]
        _link(halfedges, a, hbl)
        _link(halfedges, b, har)
        _link(halfedges, ar, bl)
        if top + 2 > len(stack):
            bigger = np.empty(2 * len(stack), np.int32)
            for i in range(top):    # a loop, not a slice copy: compiles much faster
                bigger[i] = stack[i]
            stack = bigger
        stack[top] = br
        stack[top + 1] = a
        top += 2
    return stack


@njit(cache=True)
def _split_triangle(xy, triangles, halfedges, stack, t, e0, p, n1):
    """Split triangle t around p, starting at its half-edge e0 = a -> b (then b -> c, c -> a).

    t becomes (p, a, b); new triangles n1 = (p, b, c) and n1 + 1 = (p, c, a). c may be the
    ghost vertex (p outside the hull, t a ghost triangle whose real edge is e0).
    """
    e1 = _next(e0)
    e2 = _next(e1)
    a = triangles[e0]
    b = triangles[e1]
    c = triangles[e2]
    h0 = halfedges[e0]
    h1 = halfedges[e1]
    h2 = halfedges[e2]
    n2 = n1 + 1
    t3, u3, v3 = 3 * t, 3 * n1, 3 * n2
    _set_triangle(triangles, t3, p, a, b)
    _set_triangle(triangles, u3, p, b, c)
    _set_triangle(triangles, v3, p, c, a)
    _link(halfedges, t3 + 1, h0)
    _link(halfedges, u3 + 1, h1)
    _link(halfedges, v3 + 1, h2)
    _link(halfedges, t3 + 2, u3)
    _link(halfedges, u3 + 2, v3)
    _link(halfedges, v3 + 2, t3)
    stack = _legalize(xy, triangles, halfedges, stack, t3 + 1)
    stack = _legalize(xy, triangles, halfedges, stack, u3 + 1)
    stack = _legalize(xy, triangles, halfedges, stack, v3 + 1)
    return stack


@njit(cache=True)
def _split_edge(xy, triangles, halfedges, stack, e, p, n1):
    """Split the edge e = a -> b of real triangle t = (a, b, c) at p, and its twin's triangle.

    ::

              c                    c
             / \\                  /|\\
            / t \\                / | \\
           a--e--b     =>       a--p--b
            \\ u /                \\ | /
             \\ /                  \\|/
              d                    d

    t -> (p, b, c), u -> (p, c, a), n1 -> (p, a, d), n1 + 1 -> (p, d, b). d may be the ghost
    vertex (e on the hull).
    """
    t = e // 3
    f = halfedges[e]
    u = f // 3
    en = _next(e)
    ep = _prev(e)
    fn = _next(f)
    fp = _prev(f)
    a = triangles[e]
    b = triangles[en]
    c = triangles[ep]
    d = triangles[fp]
    h_en = halfedges[en]
    h_ep = halfedges[ep]
    h_fn = halfedges[fn]
    h_fp = halfedges[fp]
    n2 = n1 + 1
    t3, u3, v3, w3 = 3 * t, 3 * u, 3 * n1, 3 * n2
    _set_triangle(triangles, t3, p, b, c)
    _set_triangle(triangles, u3, p, c, a)
    _set_triangle(triangles, v3, p, a, d)
    _set_triangle(triangles, w3, p, d, b)
    _link(halfedges, t3 + 1, h_en)
    _link(halfedges, u3 + 1, h_ep)
    _link(halfedges, v3 + 1, h_fn)
    _link(halfedges, w3 + 1, h_fp)
    _link(halfedges, u3, t3 + 2)
    _link(halfedges, v3, u3 + 2)
    _link(halfedges, w3, v3 + 2)
    _link(halfedges, t3, w3 + 2)
    for edge in (t3 + 1, u3 + 1, v3 + 1, w3 + 1):
        stack = _legalize(xy, triangles, halfedges, stack, edge)
    return stack


@njit(cache=True)
def _insert_range(xy, start, stop, triangles, halfedges, state, merged_into):
    """Insert points start..stop-1 (already in insertion order).

    state : (3,) int64, [number of triangles, triangle of the last point, walk edge rotation] carried
    between calls. merged_into[i] receives the vertex a duplicate point i coincides with.
    """
    n_tri = state[0]
    t = state[1]
    k0 = state[2]
    stack = np.empty(256, np.int32)
    for p in range(start, stop):
        px = xy[2 * p]
        py = xy[2 * p + 1]
        # Visibility walk, remembering the entry edge. The first edge tested rotates from
        # step to step (a cheap stand-in for the stochastic walk's random choice).
        entry = -1
        ghost_edge = -1
        zeros = 0
        while True:
            k0 = k0 + 1 if k0 < 2 else 0
            base = 3 * t
            crossed = False
            zeros = 0
            for j in range(3):
                k = (k0 + j) % 3
                e = base + k
                if e == entry:
                    continue
                va = triangles[e]
                vb = triangles[base + (k + 1) % 3]
                o = orient2d(xy[2 * va], xy[2 * va + 1], xy[2 * vb], xy[2 * vb + 1], px, py)
                if o < 0.0:
                    f = halfedges[e]
                    if triangles[_prev(f)] == GHOST:
                        ghost_edge = f
                    else:
                        t = f // 3
                        entry = f
                    crossed = True
                    break
                if o == 0.0:
                    zeros |= 1 << k
            if not crossed or ghost_edge >= 0:
                break
        if ghost_edge >= 0:
            # outside the hull: split the ghost triangle whose real edge p sees
            stack = _split_triangle(xy, triangles, halfedges, stack, ghost_edge // 3,
                                    ghost_edge, p, n_tri)
            t = ghost_edge // 3     # now the real triangle (p, a, b)
            n_tri += 2
        elif zeros == 0:
            stack = _split_triangle(xy, triangles, halfedges, stack, t, 3 * t, p, n_tri)
            n_tri += 2
        elif zeros == 1 or zeros == 2 or zeros == 4:
            k = 0 if zeros == 1 else (1 if zeros == 2 else 2)
            stack = _split_edge(xy, triangles, halfedges, stack, 3 * t + k, p, n_tri)
            n_tri += 2
        else:
            # on two edge lines: p is their common corner, an exact duplicate
            k = 1 if zeros == 3 else (2 if zeros == 6 else 0)
            merged_into[p] = triangles[3 * t + k]
        # t still holds p and is real (flips never turn the inserted point's triangle ghost)
    state[0] = n_tri
    state[1] = t
    state[2] = k0


@njit(cache=True)
def _compact(triangles, halfedges, n_tri, order):
    """Drop ghost triangles in place; renumber vertices through ``order``, twins to the kept set.

    Kept triangle t moves to slot new_id[t] <= t, so writing front to back never overwrites
    an entry still to be read. Returns the number of kept triangles m: the result is
    ``triangles[:3m]`` and ``halfedges[:3m]``.
    """
    new_id = np.empty(n_tri, np.int32)
    m = 0
    for t in range(n_tri):
        if triangles[3 * t] == GHOST or triangles[3 * t + 1] == GHOST or triangles[3 * t + 2] == GHOST:
            new_id[t] = -1
        else:
            new_id[t] = m
            m += 1
    for t in range(n_tri):
        s = new_id[t]
        if s < 0:
            continue
        for k in range(3):
            triangles[3 * s + k] = order[triangles[3 * t + k]]
            f = halfedges[3 * t + k]
            g = new_id[f // 3]
            halfedges[3 * s + k] = -1 if g < 0 else 3 * g + f % 3
    return m


# --- rescaling ----------------------------------------------------------------------------------------

# After rescaling every coordinate is a multiple of this (see _to_unit_box).
_QUANTUM_EXPONENT = -152


def _unit_exponent(points):
    """The power of two e such that ``max |points| * 2**e`` lies in [0.5, 1)."""
    peak = float(np.abs(points).max()) if points.size else 0.0
    return 0 if peak == 0.0 else -int(np.frexp(peak)[1])


def _to_unit_box(xy, exponent):
    """Rescale coordinates in place so the predicates neither overflow nor underflow.

    xy : (2n,) float64, modified. The predicates are exact only while their products stay
    between about 1e-300 and 1e300 (degree-4 terms of ``in_circle``): points at 1e200 or
    1e-200 made them overflow or underflow, and wrong signs sent the point-location walk
    round in circles for ever. As meshoptimizer's ``rescalePositions`` does, the points are
    brought to the unit box first, here in two steps that keep ordinary input bit-exact:

    * multiply by ``2**exponent`` so the largest magnitude lies in [0.5, 1): a power of two
      is exact, so the triangulation of the caller's doubles does not change;
    * round to multiples of ``2**-152``: this only moves coordinates below ``2**-100`` of
      the largest (nothing in a real scan), and afterwards every value any predicate forms
      is a multiple of ``2**-608`` or zero, far above the underflow limit (about 2**-1022),
      and below 2**7, far from overflow. The expansion arithmetic is then exact for any
      finite input, so every walk and flip terminates.

    The result is the triangulation of the points scaled to the unit square (translation
    and uniform scaling do not change a Delaunay triangulation).
    """
    if exponent != 0:
        np.ldexp(xy, exponent, out=xy)
    tiny = np.abs(xy) < 2.0 ** (_QUANTUM_EXPONENT + 52)
    if tiny.any():
        vals = np.ldexp(xy[tiny], -_QUANTUM_EXPONENT)
        xy[tiny] = np.ldexp(np.rint(vals), _QUANTUM_EXPONENT)


# --- public API -------------------------------------------------------------------------------------

def triangulate(points, *, return_index_map: bool = False, progress=None):
    """Delaunay triangulation of 2D points.

    Parameters
    ----------
    points : (n, 2) array_like of float
        Converted to float64; not modified. Exact duplicates are merged (see ``index_map``).
    return_index_map : bool
        Also return the duplicate map.
    progress : callable(fraction: float, message: str), optional
        Called with 0 < fraction <= 1 while inserting (every million points), for long runs
        (:mod:`addon.core.progress`).

    Returns
    -------
    triangles : (m, 3) int32
        Indices into ``points``, counter-clockwise (positive orient2d), none degenerate.
        m = 2n - h - 2 for n distinct points, h of them on the hull boundary (collinear
        boundary points included: every distinct input point is a vertex).
    halfedges : (3m,) int32
        Twin of half-edge ``e`` (from ``triangles.flat[e]`` to the next corner of triangle
        ``e // 3``), or -1 on the convex hull.
    index_map : (n,) int32
        Only with ``return_index_map``: the point each input point is represented by in
        ``triangles`` (itself, or the first-inserted copy of its coordinates).

    Raises
    ------
    ValueError
        Fewer than 3 distinct points, all points collinear, NaN or infinite coordinates,
        or a wrong shape.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"triangulate: points must be (n, 2), got shape {points.shape}")
    n = len(points)
    if n < 3:
        raise ValueError(f"triangulate: need at least 3 points, got {n}")
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(f"triangulate: {len(bad)} points have NaN or infinite coordinates "
                         f"(first is point {int(bad[0])})")
    exponent = _unit_exponent(points)
    n_rounds = max(1, int(np.log2(max(n / _BRIO_MIN_ROUND, 1.0))) + 1)
    # about 4 curve cells per point: finer cells only cost time
    bits = int(min(16, max(4, np.ceil(0.5 * np.log2(n)) + 1)))
    key_bits = 2 * bits + max(1, int(n_rounds - 1).bit_length())
    # The Hilbert keys need a finite bounding box: points near +-1e308 are ordered on the
    # rescaled copy (rare, so its extra memory is not paid by ordinary scans).
    with np.errstate(over="ignore"):
        span_finite = np.isfinite(points.max(axis=0) - points.min(axis=0)).all()
    key_points = points if span_finite else np.ldexp(points, exponent)
    order = _radix_argsort(_brio_hilbert_keys(key_points, n_rounds, bits), key_bits)
    del key_points
    # Interleaved x, y in insertion order: one cache line per vertex in the kernel.
    xy = points[order].ravel()
    _to_unit_box(xy, exponent)

    _, i1, i2 = _first_triangle(xy)
    if i1 < 0:
        raise ValueError("triangulate: need at least 3 distinct points, all points are equal")
    if i2 < 0:
        raise ValueError(f"triangulate: all {n} points are collinear, there is no triangle")
    # Move the first triangle to the front of the order (two swaps; locality barely changes).
    for slot, j in ((1, i1), (2, i2)):
        order[[slot, j]] = order[[j, slot]]
        xy[[2 * slot, 2 * slot + 1, 2 * j, 2 * j + 1]] = xy[[2 * j, 2 * j + 1, 2 * slot, 2 * slot + 1]]
    if orient2d(xy[0], xy[1], xy[2], xy[3], xy[4], xy[5]) < 0.0:
        order[[1, 2]] = order[[2, 1]]
        xy[2:6] = xy[[4, 5, 2, 3]]

    capacity = 2 * n + 2                 # a closed surface over n + 1 vertices has 2n - 2
    triangles = np.empty(3 * capacity, np.int32)
    halfedges = np.empty(3 * capacity, np.int32)
    # real (0, 1, 2) and ghosts (1, 0, inf), (2, 1, inf), (0, 2, inf)
    triangles[:12] = [0, 1, 2, 1, 0, GHOST, 2, 1, GHOST, 0, 2, GHOST]
    halfedges[:12] = [3, 6, 9, 0, 11, 7, 1, 5, 10, 2, 8, 4]
    state = np.array([4, 0, 0], np.int64)
    merged_into = np.full(n, -1, np.int32)
    for start in range(3, n, _CHUNK):
        stop = min(n, start + _CHUNK)
        _insert_range(xy, start, stop, triangles, halfedges, state, merged_into)
        if progress is not None:
            progress(stop / n, f"{stop:,} of {n:,} points inserted")
    del xy
    m = _compact(triangles, halfedges, int(state[0]), order)
    # Shrink in place (realloc) rather than copy: no second set of arrays at the peak.
    triangles.resize(3 * m, refcheck=False)
    halfedges.resize(3 * m, refcheck=False)
    out_tri = triangles.reshape(m, 3)
    out_he = halfedges
    if not return_index_map:
        return out_tri, out_he
    index_map = np.arange(n, dtype=np.int32)
    dup = np.flatnonzero(merged_into >= 0)
    index_map[order[dup]] = order[merged_into[dup]]
    return out_tri, out_he, index_map


def hull_size(halfedges: np.ndarray) -> int:
    """Number of hull edges (= hull vertices) of a triangulation: twins equal to -1."""
    return int(np.count_nonzero(np.asarray(halfedges) < 0))
