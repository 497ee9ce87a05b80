"""Robust geometric predicates on float64 coordinates: ``orient2d`` and ``in_circle``.

Both return a float whose *sign* is exact for the given doubles (the value itself is an
approximation of the determinant). Each first evaluates the determinant in plain floating
point and accepts the result when its magnitude exceeds a forward error bound (Shewchuk's
stage-A bounds); only the rare uncertain cases (cocircular grid points, nearly collinear
triples, big survey coordinates with tiny spacing) fall back to exact expansion arithmetic
(error-free ``two_sum`` / ``two_product`` transformations, Shewchuk's ``grow_expansion`` and
``scale_expansion`` with zero elimination, the linear-time ``fast_expansion_sum``).

Before the expansions, two cheap exact stages take the common uncertain cases:

* *short differences* (integer and dyadic grids, where every cell is exactly cocircular and
  walks run along grid lines): when the differences are exact and have at most 26
  significant bits, their products are exact, and the rest of the determinant is checked
  with error-free transformations; no allocation, about 150 flops;
* orient2d's adaptive stages B and C (Shewchuk's ``orient2dadapt``), scalars only.

As with
Shewchuk's code the result is exact unless intermediate products underflow (differences
below about 1e-75) or overflow (coordinates above about 1e75). No rescaling is applied: the predicates are exact
on the caller's doubles, which is what the Delaunay tests check with rational arithmetic.

All functions are numba ``@njit`` kernels, callable from Python and from other kernels
(``addon.core.delaunay`` calls them in its insertion loop; numba's IR-level inline="always"
measured no faster there, and slower on the whole kernel).

References
----------
J. R. Shewchuk, "Adaptive Precision Floating-Point Arithmetic and Fast Robust Geometric
Predicates", Discrete & Computational Geometry 18 (1997) 305-363.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_EPS = 2.0 ** -53                       # half an ulp of 1.0: the unit roundoff
_SPLITTER = 2.0 ** 27 + 1.0             # splits a double into two 26-bit halves
CCW_ERRBOUND_A = (3.0 + 16.0 * _EPS) * _EPS
ICC_ERRBOUND_A = (10.0 + 96.0 * _EPS) * _EPS
CCW_ERRBOUND_B = (2.0 + 12.0 * _EPS) * _EPS
CCW_ERRBOUND_C = (9.0 + 64.0 * _EPS) * _EPS * _EPS
RESULT_ERRBOUND = (3.0 + 8.0 * _EPS) * _EPS


@njit(cache=True)
def _sgn(x):
    # a scalar branch: np.sign would pull numba's ufunc machinery into every compile
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


# --- error-free transformations -------------------------------------------------------------
# An "expansion" is a float64 array e[0:n] of non-overlapping components in increasing
# magnitude whose exact sum is the represented number; its sign is the sign of e[n-1].

@njit(cache=True)
def _two_sum(a, b):
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@njit(cache=True)
def _two_diff(a, b):
    x = a - b
    bv = a - x
    av = x + bv
    return x, (a - av) + (bv - b)


@njit(cache=True)
def _fast_two_sum(a, b):
    # requires |a| >= |b|
    x = a + b
    return x, b - (x - a)


@njit(cache=True)
def _split(a):
    c = _SPLITTER * a
    hi = c - (c - a)
    return hi, a - hi


@njit(cache=True)
def _two_product(a, b):
    x = a * b
    ahi, alo = _split(a)
    bhi, blo = _split(b)
    err = x - ahi * bhi
    err -= alo * bhi
    err -= ahi * blo
    return x, alo * blo - err


@njit(cache=True)
def _grow(e, n, b):
    """e[0:n] += b in place (zero-eliminating grow_expansion); returns the new length.

    Writing h[k] with k <= i before reading e[i + 1] makes the in-place update safe.
    """
    q = b
    k = 0
    for i in range(n):
        q, h = _two_sum(q, e[i])
        if h != 0.0:
            e[k] = h
            k += 1
    if q != 0.0 or k == 0:
        e[k] = q
        k += 1
    return k


@njit(cache=True)
def _add_into(e, n, f, m):
    """e[0:n] += f[0:m] in place; e must have room for n + m components."""
    for j in range(m):
        n = _grow(e, n, f[j])
    return n


@njit(cache=True)
def _scale(e, n, b, h):
    """h = e[0:n] * b (zero-eliminating scale_expansion); returns the length of h."""
    q, hh = _two_product(e[0], b)
    k = 0
    if hh != 0.0:
        h[k] = hh
        k += 1
    for i in range(1, n):
        p1, p0 = _two_product(e[i], b)
        s, hh = _two_sum(q, p0)
        if hh != 0.0:
            h[k] = hh
            k += 1
        q, hh = _fast_two_sum(p1, s)
        if hh != 0.0:
            h[k] = hh
            k += 1
    if q != 0.0 or k == 0:
        h[k] = q
        k += 1
    return k


@njit(cache=True)
def _mul(e, n, f, m, out, tmp):
    """out = e[0:n] * f[0:m]; tmp needs 2n slots, out 2nm; returns the length of out."""
    k = 0
    for j in range(m):
        t = _scale(e, n, f[j], tmp)
        if k == 0:
            for i in range(t):         # a loop, not a slice copy: compiles in a fraction
                out[i] = tmp[i]
            k = t
        else:
            k = _add_into(out, k, tmp, t)
    return k


@njit(cache=True)
def _diff_expansion(a, b, out):
    """out = a - b exactly as an expansion of 1 or 2 components; returns its length."""
    x, y = _two_diff(a, b)
    if y == 0.0:
        out[0] = x
        return 1
    out[0] = y
    out[1] = x
    return 2


@njit(cache=True)
def _negate(e, n):
    for i in range(n):
        e[i] = -e[i]


@njit(cache=True)
def _sum(e, n, f, m, h):
    """h = e[0:n] + f[0:m] in linear time (Shewchuk's fast_expansion_sum_zeroelim).

    e and f are non-overlapping expansions (as every routine here produces); h must not
    alias either. Returns the length of h.
    """
    i = 0
    j = 0
    enow = e[0]
    fnow = f[0]
    if (fnow > enow) == (fnow > -enow):
        q = enow
        i += 1
        if i < n:
            enow = e[i]
    else:
        q = fnow
        j += 1
        if j < m:
            fnow = f[j]
    k = 0
    while i < n and j < m:
        if (fnow > enow) == (fnow > -enow):
            q, hh = _two_sum(q, enow)
            i += 1
            if i < n:
                enow = e[i]
        else:
            q, hh = _two_sum(q, fnow)
            j += 1
            if j < m:
                fnow = f[j]
        if hh != 0.0:
            h[k] = hh
            k += 1
    while i < n:
        q, hh = _two_sum(q, e[i])
        i += 1
        if hh != 0.0:
            h[k] = hh
            k += 1
    while j < m:
        q, hh = _two_sum(q, f[j])
        j += 1
        if hh != 0.0:
            h[k] = hh
            k += 1
    if q != 0.0 or k == 0:
        h[k] = q
        k += 1
    return k


@njit(cache=True)
def _two_two_diff_sign(a1, a0, b1, b0):
    """Exact sign of (a1 + a0) - (b1 + b0) for two-component expansions (Two_Two_Diff)."""
    # Two_One_Diff(a1, a0, b0) -> (j, z, x0); Two_One_Diff(j, z, b1) -> (x3, x2, x1)
    i, x0 = _two_diff(a0, b0)
    j, z = _two_sum(a1, i)
    i, x1 = _two_diff(z, b1)
    x3, x2 = _two_sum(j, i)
    for x in (x3, x2, x1, x0):
        if x != 0.0:
            return 1.0 if x > 0.0 else -1.0
    return 0.0


@njit(cache=True)
def _sum_at(w, eo, n, fo, m, ho):
    """w[ho:] = w[eo:eo+n] + w[fo:fo+m] (as :func:`_sum`, on offsets into one array)."""
    i = 0
    j = 0
    enow = w[eo]
    fnow = w[fo]
    if (fnow > enow) == (fnow > -enow):
        q = enow
        i += 1
        if i < n:
            enow = w[eo + i]
    else:
        q = fnow
        j += 1
        if j < m:
            fnow = w[fo + j]
    k = 0
    while i < n and j < m:
        if (fnow > enow) == (fnow > -enow):
            q, hh = _two_sum(q, enow)
            i += 1
            if i < n:
                enow = w[eo + i]
        else:
            q, hh = _two_sum(q, fnow)
            j += 1
            if j < m:
                fnow = w[fo + j]
        if hh != 0.0:
            w[ho + k] = hh
            k += 1
    while i < n:
        q, hh = _two_sum(q, w[eo + i])
        i += 1
        if hh != 0.0:
            w[ho + k] = hh
            k += 1
    while j < m:
        q, hh = _two_sum(q, w[fo + j])
        j += 1
        if hh != 0.0:
            w[ho + k] = hh
            k += 1
    if q != 0.0 or k == 0:
        w[ho + k] = q
        k += 1
    return k


@njit(cache=True)
def _scale_at(w, eo, n, b, ho):
    """w[ho:] = w[eo:eo+n] * b (as :func:`_scale`, on offsets into one array)."""
    q, hh = _two_product(w[eo], b)
    k = 0
    if hh != 0.0:
        w[ho] = hh
        k = 1
    for i in range(1, n):
        p1, p0 = _two_product(w[eo + i], b)
        t, hh = _two_sum(q, p0)
        if hh != 0.0:
            w[ho + k] = hh
            k += 1
        q, hh = _fast_two_sum(p1, t)
        if hh != 0.0:
            w[ho + k] = hh
            k += 1
    if q != 0.0 or k == 0:
        w[ho + k] = q
        k += 1
    return k


@njit(cache=True)
def _lifted_term(w, ux, uy, vx, vy, wx, wy, out):
    """w[out:] = (ux^2 + uy^2) * (vx * wy - wx * vy) exactly; returns its length (<= 32)."""
    # scratch layout in w: 0..1 pa, 2..3 pb, 4..7 bc, 8..15 t8, 16..31 xx, 32..47 yy
    w[1], w[0] = _two_product(vx, wy)
    p1, p0 = _two_product(wx, vy)
    w[3] = -p1
    w[2] = -p0
    nbc = _sum_at(w, 0, 2, 2, 2, 4)
    n8 = _scale_at(w, 4, nbc, ux, 8)
    nx = _scale_at(w, 8, n8, ux, 16)
    n8 = _scale_at(w, 4, nbc, uy, 8)
    ny = _scale_at(w, 8, n8, uy, 32)
    return _sum_at(w, 16, nx, 32, ny, out)


@njit(cache=True)
def _in_circle_exact_differences(adx, ady, bdx, bdy, cdx, cdy):
    """Exact sign of the in-circle determinant when the six differences are exact doubles.

    Shewchuk's stage B: products are two-component expansions, the 3 x 3 determinant is at
    most 96 components, summed in linear time. Grids and survey coordinates with small
    spacing (Sterbenz: nearby doubles subtract exactly) almost always end here. One scratch
    array, addressed by offsets, keeps it to a single allocation.
    """
    w = np.empty(352)
    na = _lifted_term(w, adx, ady, bdx, bdy, cdx, cdy, 48)       # 48..79
    nb = _lifted_term(w, bdx, bdy, cdx, cdy, adx, ady, 80)       # 80..111
    nc = _lifted_term(w, cdx, cdy, adx, ady, bdx, bdy, 112)      # 112..143
    nab = _sum_at(w, 48, na, 80, nb, 144)                        # 144..207
    k = _sum_at(w, 144, nab, 112, nc, 208)                       # 208..303
    return _sgn(w[208 + k - 1])


@njit(cache=True)
def _in_circle_short(adx, ady, bdx, bdy, cdx, cdy):
    """Exact sign of the in-circle determinant when plain floats compute it without error.

    The six (exact) differences are checked to have at most 26 significant bits (Dekker's
    split leaves no low half), so their pairwise products are exact doubles; every later
    sum and product is checked with an error-free transformation to have no rounding error.
    Then the float determinant *is* the exact one. Integer and dyadic grids (every cell
    exactly cocircular, the common case behind the filter's failures) end here with about
    150 flops and no allocation. Returns 2.0 when any step rounds: the caller then takes the
    expansion path.
    """
    for v in (adx, ady, bdx, bdy, cdx, cdy):
        if _split(v)[1] != 0.0:
            return 2.0
    # 26 + 26 significant bits: these products are exact
    c1, t1 = _two_diff(bdx * cdy, cdx * bdy)
    c2, t2 = _two_diff(cdx * ady, adx * cdy)
    c3, t3 = _two_diff(adx * bdy, bdx * ady)
    l1, u1 = _two_sum(adx * adx, ady * ady)
    l2, u2 = _two_sum(bdx * bdx, bdy * bdy)
    l3, u3 = _two_sum(cdx * cdx, cdy * cdy)
    if t1 != 0.0 or t2 != 0.0 or t3 != 0.0 or u1 != 0.0 or u2 != 0.0 or u3 != 0.0:
        return 2.0
    p1, q1 = _two_product(l1, c1)
    p2, q2 = _two_product(l2, c2)
    p3, q3 = _two_product(l3, c3)
    if q1 != 0.0 or q2 != 0.0 or q3 != 0.0:
        return 2.0
    s12, r1 = _two_sum(p1, p2)
    det, r2 = _two_sum(s12, p3)
    if r1 != 0.0 or r2 != 0.0:
        return 2.0
    return _sgn(det)


# --- exact fallbacks ----------------------------------------------------------------------------

@njit(cache=True)
def _cross_exact(ux, nux, uy, nuy, vx, nvx, vy, nvy, out, t1, t2):
    """out = ux * vy - uy * vx for expansions; returns the length of out."""
    k = _mul(ux, nux, vy, nvy, out, t2)
    m = _mul(uy, nuy, vx, nvx, t1, t2)
    _negate(t1, m)
    return _add_into(out, k, t1, m)


@njit(cache=True)
def orient2d_exact(ax, ay, bx, by, cx, cy):
    """Exact sign of orient2d as -1.0, 0.0 or 1.0 (see :func:`orient2d`)."""
    acx, acx_t = _two_diff(ax, cx)
    acy, acy_t = _two_diff(ay, cy)
    bcx, bcx_t = _two_diff(bx, cx)
    bcy, bcy_t = _two_diff(by, cy)
    if acx_t == 0.0 and acy_t == 0.0 and bcx_t == 0.0 and bcy_t == 0.0:
        if (_split(acx)[1] == 0.0 and _split(acy)[1] == 0.0 and _split(bcx)[1] == 0.0
                and _split(bcy)[1] == 0.0):
            # at most 26 significant bits each: both products are exact, and a rounded
            # difference of two doubles has the sign of the exact one
            return _sgn(acx * bcy - acy * bcx)
        l1, l0 = _two_product(acx, bcy)
        r1, r0 = _two_product(acy, bcx)
        return _two_two_diff_sign(l1, l0, r1, r0)
    return _orient2d_exact_general(ax, ay, bx, by, cx, cy)


@njit(cache=True)
def _orient2d_exact_general(ax, ay, bx, by, cx, cy):
    acx = np.empty(2)
    acy = np.empty(2)
    bcx = np.empty(2)
    bcy = np.empty(2)
    nacx = _diff_expansion(ax, cx, acx)
    nacy = _diff_expansion(ay, cy, acy)
    nbcx = _diff_expansion(bx, cx, bcx)
    nbcy = _diff_expansion(by, cy, bcy)
    out = np.empty(32)
    t1 = np.empty(16)
    t2 = np.empty(8)
    k = _cross_exact(acx, nacx, acy, nacy, bcx, nbcx, bcy, nbcy, out, t1, t2)
    return _sgn(out[k - 1])


@njit(cache=True)
def in_circle_exact(ax, ay, bx, by, cx, cy, dx, dy):
    """Exact sign of in_circle as -1.0, 0.0 or 1.0 (see :func:`in_circle`)."""
    adx, adx_t = _two_diff(ax, dx)
    ady, ady_t = _two_diff(ay, dy)
    bdx, bdx_t = _two_diff(bx, dx)
    bdy, bdy_t = _two_diff(by, dy)
    cdx, cdx_t = _two_diff(cx, dx)
    cdy, cdy_t = _two_diff(cy, dy)
    if (adx_t == 0.0 and ady_t == 0.0 and bdx_t == 0.0 and bdy_t == 0.0 and cdx_t == 0.0
            and cdy_t == 0.0):
        s = _in_circle_short(adx, ady, bdx, bdy, cdx, cdy)
        if s != 2.0:
            return s
        return _in_circle_exact_differences(adx, ady, bdx, bdy, cdx, cdy)
    return _in_circle_exact_general(ax, ay, bx, by, cx, cy, dx, dy)


@njit(cache=True)
def _in_circle_exact_general(ax, ay, bx, by, cx, cy, dx, dy):
    """in_circle_exact for any input: differences as two-component expansions (slow, rare)."""
    d = np.empty((6, 2))
    nd = np.empty(6, np.int64)
    nd[0] = _diff_expansion(ax, dx, d[0])
    nd[1] = _diff_expansion(ay, dy, d[1])
    nd[2] = _diff_expansion(bx, dx, d[2])
    nd[3] = _diff_expansion(by, dy, d[3])
    nd[4] = _diff_expansion(cx, dx, d[4])
    nd[5] = _diff_expansion(cy, dy, d[5])
    # Component counts: difference <= 2, product of two <= 8, lift / cross <= 16,
    # lift * cross <= 512, the total <= 1536.
    total = np.empty(1536)
    cross = np.empty(16)
    lift = np.empty(16)
    sq = np.empty(8)
    term = np.empty(512)
    t1 = np.empty(16)
    t2 = np.empty(32)
    k_total = 0
    for r in range(3):
        # rows (a, b, c): term_r = lift(r) * cross(r+1, r+2)
        i = 2 * r
        j = 2 * ((r + 1) % 3)
        m = 2 * ((r + 2) % 3)
        nc = _cross_exact(d[j], nd[j], d[j + 1], nd[j + 1], d[m], nd[m], d[m + 1], nd[m + 1],
                          cross, t1, t2)
        nl = _mul(d[i], nd[i], d[i], nd[i], lift, t2)
        ns = _mul(d[i + 1], nd[i + 1], d[i + 1], nd[i + 1], sq, t2)
        nl = _add_into(lift, nl, sq, ns)
        nt = _mul(lift, nl, cross, nc, term, t2)
        if k_total == 0:
            for i in range(nt):
                total[i] = term[i]
            k_total = nt
        else:
            k_total = _add_into(total, k_total, term, nt)
    return _sgn(total[k_total - 1])


# --- filtered predicates ------------------------------------------------------------------------

@njit(cache=True)
def orient2d(ax, ay, bx, by, cx, cy):
    """Orientation of the triangle (a, b, c).

    Returns
    -------
    float
        Positive when a, b, c turn counter-clockwise, negative when clockwise, 0.0 when
        exactly collinear. The sign is exact; the magnitude approximates twice the area.
    """
    detleft = (ax - cx) * (by - cy)
    detright = (ay - cy) * (bx - cx)
    det = detleft - detright
    if detleft > 0.0:
        if detright <= 0.0:
            return det
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return det
        detsum = -detleft - detright
    else:
        return det
    if det >= CCW_ERRBOUND_A * detsum or -det >= CCW_ERRBOUND_A * detsum:
        return det
    return _orient2d_adapt(ax, ay, bx, by, cx, cy, detsum)


@njit(cache=True)
def _orient2d_adapt(ax, ay, bx, by, cx, cy, detsum):
    """Shewchuk's orient2dadapt stages B and C (scalars only), then the exact sign.

    Stage B takes the rounded differences' products exactly (four components); stage C adds
    the first-order effect of the differences' rounding tails. Nearly collinear points off
    a grid (scan lines, rounded parametric lines) are decided here without the allocating
    expansion path.
    """
    acx = ax - cx
    bcx = bx - cx
    acy = ay - cy
    bcy = by - cy
    dl, dlt = _two_product(acx, bcy)
    dr, drt = _two_product(acy, bcx)
    # Two_Two_Diff(dl, dlt, dr, drt) -> x3 x2 x1 x0, the exact value of dl + dlt - dr - drt
    i, x0 = _two_diff(dlt, drt)
    j, z = _two_sum(dl, i)
    i, x1 = _two_diff(z, dr)
    x3, x2 = _two_sum(j, i)
    det = ((x0 + x1) + x2) + x3
    errbound = CCW_ERRBOUND_B * detsum
    if det >= errbound or -det >= errbound:
        return det
    acxt = _two_diff(ax, cx)[1]
    bcxt = _two_diff(bx, cx)[1]
    acyt = _two_diff(ay, cy)[1]
    bcyt = _two_diff(by, cy)[1]
    if acxt == 0.0 and acyt == 0.0 and bcxt == 0.0 and bcyt == 0.0:
        return det          # exact differences: x3..x0 is the exact determinant
    errbound = CCW_ERRBOUND_C * detsum + RESULT_ERRBOUND * abs(det)
    det += (acx * bcyt + bcy * acxt) - (acy * bcxt + bcx * acyt)
    if det >= errbound or -det >= errbound:
        return det
    return orient2d_exact(ax, ay, bx, by, cx, cy)


@njit(cache=True)
def in_circle(ax, ay, bx, by, cx, cy, dx, dy):
    """Position of d against the circle through a, b, c (given counter-clockwise).

    Returns
    -------
    float
        Positive when d lies strictly inside the circle, negative when outside, 0.0 when
        the four points are exactly cocircular. The sign is exact (it flips if a, b, c are
        clockwise).
    """
    adx = ax - dx
    bdx = bx - dx
    cdx = cx - dx
    ady = ay - dy
    bdy = by - dy
    cdy = cy - dy
    bdxcdy = bdx * cdy
    cdxbdy = cdx * bdy
    alift = adx * adx + ady * ady
    cdxady = cdx * ady
    adxcdy = adx * cdy
    blift = bdx * bdx + bdy * bdy
    adxbdy = adx * bdy
    bdxady = bdx * ady
    clift = cdx * cdx + cdy * cdy
    det = (alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady))
    permanent = ((abs(bdxcdy) + abs(cdxbdy)) * alift + (abs(cdxady) + abs(adxcdy)) * blift
                 + (abs(adxbdy) + abs(bdxady)) * clift)
    bound = ICC_ERRBOUND_A * permanent
    if det > bound or -det > bound:
        return det
    return in_circle_exact(ax, ay, bx, by, cx, cy, dx, dy)
