"""Garland–Heckbert error quadrics on flat arrays.

A quadric is stored as the 10 distinct coefficients of the symmetric 4x4 matrix
``Q = [[A, b], [b^T, c]]`` in the order ``a2 ab ac ad b2 bc bd c2 cd d2`` (one row of an
(n, 10) float64 array per vertex), so that the error of a point ``p`` is
``p^T A p + 2 b.p + c``: the weighted sum of squared distances to the planes summed into it.
Face planes are weighted by triangle area; boundary edges add a plane through the edge that
is perpendicular to its face, with a large weight, so that an open border can only slide
along itself (Garland & Heckbert 1997, section 6.2).

The kernels are small numba functions over plain arrays (per-vertex quadrics are summed by
the simplifier, :mod:`addon.core.simplify`). References: M. Garland and P. Heckbert, "Surface
simplification using quadric error metrics", SIGGRAPH 1997; H. Hoppe, "New quadric metric for
simplifying meshes with appearance attributes", 1999 (colour handled here as a cost term).
"""

from __future__ import annotations

import numpy as np

# the simplify package takes njit, prange and get_num_threads from here too.
from numba import get_num_threads, njit, prange  # noqa: F401
from numba.core import cgutils, types
from numba.extending import intrinsic


@intrinsic
def borrow(typingctx, arr):
    """The same array without its reference count (meminfo NULL).

    numba increfs and decrefs (atomically) every array argument of every call; the small
    helpers here take up to 20 arrays and run millions of times, which made those atomic
    counts more than half of the run time. The kernels call this on their arguments once at
    entry and hand the borrowed views to the helpers, whose counting then is a NULL check.
    The caller keeps the real arrays alive for the whole call; a borrowed view must never
    be returned or stored.
    """
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, value=args[0])
        out = context.make_array(sig.return_type)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return arr(arr), codegen


#: weight of a boundary plane relative to the squared length of its edge (the simplifier's
#: default ``SimplifyOptions.boundary_weight``). Scan borders are jagged (dropouts on the
#: scanner grid) and every border vertex gathers the planes of two edges at an angle, so a
#: heavy weight pins them and the face budget goes to the borders (figures: the notes of
#: tests/bench/bench_simplify.py)
BOUNDARY_WEIGHT = 3.0


@njit(cache=True, error_model="numpy", inline="always")
def add_plane(Q, W, i, a, b, c, d, w):
    """Add ``w`` times the plane ``a x + b y + c z + d = 0`` (unit normal) to quadric ``i``."""
    Q[i, 0] += w * a * a
    Q[i, 1] += w * a * b
    Q[i, 2] += w * a * c
    Q[i, 3] += w * a * d
    Q[i, 4] += w * b * b
    Q[i, 5] += w * b * c
    Q[i, 6] += w * b * d
    Q[i, 7] += w * c * c
    Q[i, 8] += w * c * d
    Q[i, 9] += w * d * d
    W[i] += w


@njit(cache=True, error_model="numpy")
def triangle_normal(P, T, t):
    """Unnormalised normal of triangle ``t`` (twice its area vector), as three floats."""
    return corner_normal(P, T[t, 0], T[t, 1], T[t, 2])


@njit(cache=True, error_model="numpy", inline="always")
def corner_normal(P, i0, i1, i2):
    """Unnormalised normal (twice the area vector) of the triangle of vertices ``i0, i1, i2``
    of ``P``, counter-clockwise, as three floats."""
    ux = P[i1, 0] - P[i0, 0]
    uy = P[i1, 1] - P[i0, 1]
    uz = P[i1, 2] - P[i0, 2]
    vx = P[i2, 0] - P[i0, 0]
    vy = P[i2, 1] - P[i0, 1]
    vz = P[i2, 2] - P[i0, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@njit(cache=True, error_model="numpy")
def _unit(x, y, z):
    """(x, y, z) divided by its length, and the length; a zero vector comes back unchanged
    with length 0.0 (callers skip it)."""
    length = np.sqrt(x * x + y * y + z * z)
    if length == 0.0:
        return x, y, z, 0.0
    return x / length, y / length, z / length, length


@njit(cache=True, error_model="numpy")
def face_quadrics(P, T, Q, W):
    """Accumulate the area-weighted plane of every triangle into its three vertices.

    P : (n, 3) float64 positions; T : (m, 3) int64 triangles; Q : (n, 10) float64 and
    W : (n,) float64 are updated in place (W sums the plane weights). Zero-area triangles
    have no plane and add nothing.
    """
    P, T, Q, W = borrow(P), borrow(T), borrow(Q), borrow(W)
    for t in range(T.shape[0]):
        nx, ny, nz = triangle_normal(P, T, t)
        nx, ny, nz, length = _unit(nx, ny, nz)
        if length == 0.0:
            continue
        i0, i1, i2 = T[t, 0], T[t, 1], T[t, 2]
        d = -(nx * P[i0, 0] + ny * P[i0, 1] + nz * P[i0, 2])
        w = 0.5 * length
        add_plane(Q, W, i0, nx, ny, nz, d, w)
        add_plane(Q, W, i1, nx, ny, nz, d, w)
        add_plane(Q, W, i2, nx, ny, nz, d, w)


@njit(cache=True, error_model="numpy")
def boundary_quadrics(P, T, edge_tri, edge_a, edge_b, Q, W, weight):
    """Add, for every boundary edge ``a -> b`` of triangle ``edge_tri``, the plane through the
    edge perpendicular to the triangle, weighted by ``weight * |b - a|^2``, to ``a`` and ``b``.
    """
    P, T, Q, W = borrow(P), borrow(T), borrow(Q), borrow(W)
    for k in range(edge_tri.shape[0]):
        t, a, b = edge_tri[k], edge_a[k], edge_b[k]
        nx, ny, nz = triangle_normal(P, T, t)
        ex = P[b, 0] - P[a, 0]
        ey = P[b, 1] - P[a, 1]
        ez = P[b, 2] - P[a, 2]
        # m = e x n lies in the face plane, perpendicular to the edge
        mx, my, mz, length = _unit(ey * nz - ez * ny, ez * nx - ex * nz, ex * ny - ey * nx)
        if length == 0.0:
            continue
        d = -(mx * P[a, 0] + my * P[a, 1] + mz * P[a, 2])
        w = weight * (ex * ex + ey * ey + ez * ez)
        add_plane(Q, W, a, mx, my, mz, d, w)
        add_plane(Q, W, b, mx, my, mz, d, w)


@njit(cache=True, error_model="numpy")
def quadric_error(q, x, y, z):
    """Error ``p^T Q p`` of the point (x, y, z) for one quadric ``q`` (10 floats: a row of the
    (n, 10) array, or the tuple of :func:`summed_quadric`)."""
    return (q[0] * x * x + 2.0 * q[1] * x * y + 2.0 * q[2] * x * z + 2.0 * q[3] * x
            + q[4] * y * y + 2.0 * q[5] * y * z + 2.0 * q[6] * y
            + q[7] * z * z + 2.0 * q[8] * z + q[9])


@njit(cache=True, error_model="numpy")
def summed_quadric(Q, a, b):
    """``Q[a] + Q[b]`` as a tuple of 10 floats (registers, not a buffer: the edge costs run
    millions of times)."""
    return (Q[a, 0] + Q[b, 0], Q[a, 1] + Q[b, 1], Q[a, 2] + Q[b, 2], Q[a, 3] + Q[b, 3],
            Q[a, 4] + Q[b, 4], Q[a, 5] + Q[b, 5], Q[a, 6] + Q[b, 6], Q[a, 7] + Q[b, 7],
            Q[a, 8] + Q[b, 8], Q[a, 9] + Q[b, 9])


@njit(cache=True, error_model="numpy")
def optimum(q):
    """Minimiser of quadric ``q`` (a tuple, :func:`summed_quadric`): ``(ok, x, y, z)``, the
    solution of ``A p = -b``.

    ``ok`` is False (and the point zeros) when A is near singular, e.g. for a flat or a
    straight neighbourhood, where the caller falls back to the endpoints or the midpoint.
    """
    a00, a01, a02, a11, a12, a22 = q[0], q[1], q[2], q[4], q[5], q[7]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = a00 + a11 + a22
    # relative test: det is cubic in the weights, so compare with the cube of the trace. The
    # bound sits just above rounding: a finely tessellated smooth surface has faces within an
    # angle t of each other around a vertex, det / trace^3 ~ t^4, about 1e-9 on a 1000 x 1000
    # torus, and falling back to the endpoints there cost 30 % RMS. A solution from a nearly
    # singular system that lands far from the edge is rejected by the caller.
    if scale <= 0.0 or abs(det) <= 1e-13 * scale * scale * scale:
        return False, 0.0, 0.0, 0.0
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    bx, by, bz = -q[3], -q[6], -q[8]
    return (True, (c00 * bx + c01 * by + c02 * bz) / det, (c01 * bx + c11 * by + c12 * bz) / det,
            (c02 * bx + c12 * by + c22 * bz) / det)
