"""Edge costs, one function per method (:func:`_quadric_edge`, :func:`_melax_cost`), and
:func:`_edge_cost` / :func:`_edge_cost_shared`, which check the roles and call the method's
(``-> cost, keep, remove``; the new position of ``keep`` goes to ``pbuf``). Those two are
inlined into their callers and the quadric cost takes only the arrays it reads: called per
edge with every array of the mesh, the calls cost several times the arithmetic (the notes of
``tests/bench/bench_simplify.py``). The random method has no cost (see ``sweep.py``).

* quadric: ``Q_a + Q_b`` at the optimal point (a 3x3 solve), falling back to the best of the
  endpoints and the midpoint when that point is ill-defined; plus, when colours are given,
  ``color_weight^2 * W * |c_a - c_b|^2`` (W = the quadric's plane weight), so edges across a
  colour border are collapsed last and the scan colours do not smear.
* melax: ``|a - b| * (sqrt(max_f min_n (1 - n_f . n_n) / 2) + floor)`` over the faces f around
  the removed vertex and the faces n on the edge, collapsing into the other endpoint (Melax
  1998, with the square root); along a border the bend of the border counts as curvature too,
  at ``melax_border_bend`` of its weight. Figures behind both choices: the notes of
  ``tests/bench/bench_simplify.py``.
"""

from __future__ import annotations

import math

from ..quadric import njit, optimum, quadric_error, summed_quadric
from .checks import _roles
from .options import (INF as _INF, P_COLOR_W2, P_MELAX_BORDER_BEND, P_MELAX_FLOOR, QUADRIC)
from .topology import _has, _normal, _shared


@njit(cache=True, error_model="numpy")
def _quadric_edge(a, b, role, P, Q, W, C, color_w2):
    """Garland-Heckbert cost of collapsing (a, b) at the best placement, plus the colour term
    (``color_w2`` > 0); returns ``(cost, keep, remove, x, y, z)``, (x, y, z) the new position
    of ``keep``. ``role`` (from :func:`checks._roles`, not 0): 1 either end may go, 2 only a,
    3 only b.

    It takes only the arrays it reads, and scalars: a helper with the common signature of 16
    arrays cost more in the call (numba passes every array as its whole struct) than in the
    arithmetic (1.47 M edges: 0.44 s called, 0.07 s written out; bench_simplify's notes)."""
    q = summed_quadric(Q, a, b)
    if role == 2 or role == 3:
        keep = b if role == 2 else a
        bx, by, bz = P[keep, 0], P[keep, 1], P[keep, 2]
        cost = quadric_error(q, bx, by, bz)
    else:
        # candidates: the optimum (when well defined and near the edge), both ends, midpoint
        ex, ey, ez = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        elen2 = ex * ex + ey * ey + ez * ez
        mx, my, mz = 0.5 * (P[a, 0] + P[b, 0]), 0.5 * (P[a, 1] + P[b, 1]), 0.5 * (P[a, 2] + P[b, 2])
        ok, ox, oy, oz = optimum(q)
        near = False
        if ok:
            dx, dy, dz = ox - mx, oy - my, oz - mz
            # an optimum far from the edge comes from a nearly singular system
            near = dx * dx + dy * dy + dz * dz <= 4.0 * elen2
        if near:
            # A is positive definite here (the solve passed its determinant test), so the
            # optimum is the minimum of the quadric over all points: no endpoint or midpoint
            # can cost less, and this, the usual case inside a surface, needs one evaluation
            bx, by, bz = ox, oy, oz
            best = quadric_error(q, bx, by, bz)
        else:
            best = quadric_error(q, mx, my, mz)
            bx, by, bz = mx, my, mz
            e = quadric_error(q, P[a, 0], P[a, 1], P[a, 2])
            if e < best:
                best, bx, by, bz = e, P[a, 0], P[a, 1], P[a, 2]
            e = quadric_error(q, P[b, 0], P[b, 1], P[b, 2])
            if e < best:
                best, bx, by, bz = e, P[b, 0], P[b, 1], P[b, 2]
        cost = best
        da = (P[a, 0] - bx) ** 2 + (P[a, 1] - by) ** 2 + (P[a, 2] - bz) ** 2
        db = (P[b, 0] - bx) ** 2 + (P[b, 1] - by) ** 2 + (P[b, 2] - bz) ** 2
        keep = a if da <= db else b
    remove = b if keep == a else a
    if cost < 0.0:
        cost = 0.0
    if color_w2 > 0.0:
        dc = ((C[a, 0] - C[b, 0]) ** 2 + (C[a, 1] - C[b, 1]) ** 2 + (C[a, 2] - C[b, 2]) ** 2)
        cost += color_w2 * (W[a] + W[b]) * dc
    return cost, keep, remove, bx, by, bz


@njit(cache=True, error_model="numpy")
def _melax_cost(a, b, shared, role, params, P, Q, W, C, T, tdead, R, tstart, tcount, qbuf,
                pbuf):
    """Melax's directed cost: the removed vertex goes onto the kept one (the cheaper way round
    that ``role`` allows); inf when no direction works."""
    floor = params[P_MELAX_FLOOR]
    border_bend = params[P_MELAX_BORDER_BEND]
    best = _INF
    keep = -1
    elen = math.sqrt((P[b, 0] - P[a, 0]) ** 2 + (P[b, 1] - P[a, 1]) ** 2 + (P[b, 2] - P[a, 2]) ** 2)
    # unit normals of the (one or two) faces on the edge
    s1x = s1y = s1z = s2x = s2y = s2z = 0.0
    n_on = 0
    for i in range(tstart[a], tstart[a] + tcount[a]):
        s = R[i]
        if tdead[s] or not _has(T, s, b):
            continue
        sx, sy, sz = _normal(P, T, s, -1, 0.0, 0.0, 0.0)
        sl = math.sqrt(sx * sx + sy * sy + sz * sz)
        if sl == 0.0:
            continue
        if n_on == 0:
            s1x, s1y, s1z = sx / sl, sy / sl, sz / sl
        else:
            s2x, s2y, s2z = sx / sl, sy / sl, sz / sl
        n_on += 1
    for d in range(2):
        r = a if d == 0 else b
        k = b if d == 0 else a
        if d == 0 and role == 3:
            continue
        if d == 1 and role == 2:
            continue
        curv = 0.0
        for i in range(tstart[r], tstart[r] + tcount[r]):
            f = R[i]
            if tdead[f]:
                continue
            fx, fy, fz = _normal(P, T, f, -1, 0.0, 0.0, 0.0)
            fl = math.sqrt(fx * fx + fy * fy + fz * fz)
            if fl == 0.0 or n_on == 0:
                continue
            lowest = 0.5 * (1.0 - (fx * s1x + fy * s1y + fz * s1z) / fl)
            if n_on > 1:
                val = 0.5 * (1.0 - (fx * s2x + fy * s2y + fz * s2z) / fl)
                if val < lowest:
                    lowest = val
            if lowest > curv:
                curv = lowest
        if shared == 1:
            # along a border the border's own bend counts as curvature: a straight border
            # vertex is free to go, a corner is not (Melax treats borders as sharp). It counts
            # at ``melax_border_bend`` of a surface bend: a border vertex that goes shifts the
            # edge of the surface within the surface, which moves only a strip along the border
            # away from the input, while a bend across the surface moves the whole patch; and
            # scan borders are jagged, so at full weight Melax spent the face budget on them
            ex, ey, ez = (P[k, 0] - P[r, 0]) / elen, (P[k, 1] - P[r, 1]) / elen, (P[k, 2] - P[r, 2]) / elen
            for i in range(tstart[r], tstart[r] + tcount[r]):
                f = R[i]
                if tdead[f]:
                    continue
                for c in range(3):
                    o = T[f, c]
                    if o == r or o == k or _shared(r, o, T, tdead, R, tstart, tcount) != 1:
                        continue
                    ox, oy, oz = P[r, 0] - P[o, 0], P[r, 1] - P[o, 1], P[r, 2] - P[o, 2]
                    ol = math.sqrt(ox * ox + oy * oy + oz * oz)
                    if ol > 0.0:
                        bend = (border_bend ** 2
                                * 0.5 * (1.0 - (ox * ex + oy * ey + oz * ez) / ol))
                        if bend > curv:
                            curv = bend
        # Melax's curvature (1 - cos) / 2 is sin^2 of half the bend; a vertex moved a length
        # L across a bend deviates from the surface by about L sin(bend / 2), so the square
        # root makes the cost that distance. The floor under it: on flat and gently curved
        # parts pure Melax costs all edges about the same (zero) and collapses them in any
        # order, leaving uneven triangles; with the floor, short edges go first there
        cost = elen * (math.sqrt(curv) + floor)
        if cost < best:
            best = cost
            keep = k
    if keep < 0:
        return _INF, -1, -1
    pbuf[0], pbuf[1], pbuf[2] = P[keep, 0], P[keep, 1], P[keep, 2]
    return best, keep, (b if keep == a else a)


@njit(cache=True, error_model="numpy", inline="always")
def _edge_cost(a, b, method, keep_boundary, params, P, Q, W, C, T, tdead, R, tstart, tcount,
               locked, bnd, qbuf, pbuf):
    """Cost of collapsing edge (a, b) by ``method`` (quadric or Melax). Returns ``(cost, keep,
    remove)``; the new position of ``keep`` is written to ``pbuf``. ``cost`` is inf when the
    edge may not collapse. Inlined into its callers, as :func:`_edge_cost_shared`."""
    shared = _shared(a, b, T, tdead, R, tstart, tcount)
    return _edge_cost_shared(a, b, shared, method, keep_boundary, params, P, Q, W, C, T, tdead,
                             R, tstart, tcount, locked, bnd, qbuf, pbuf)


@njit(cache=True, error_model="numpy", inline="always")
def _edge_cost_shared(a, b, shared, method, keep_boundary, params, P, Q, W, C, T, tdead, R,
                      tstart, tcount, locked, bnd, qbuf, pbuf):
    """:func:`_edge_cost` with the live faces on the edge, ``shared``, already counted (by
    :func:`topology._ring_shared`). Inlined into its callers (numba's ``inline="always"``):
    called per edge with its 16 arrays it cost more than the costing itself."""
    role = _roles(a, b, shared, locked, bnd, keep_boundary)
    if role == 0:
        return _INF, -1, -1
    if method == QUADRIC:
        cost, keep, remove, x, y, z = _quadric_edge(a, b, role, P, Q, W, C, params[P_COLOR_W2])
        pbuf[0], pbuf[1], pbuf[2] = x, y, z
        return cost, keep, remove
    return _melax_cost(a, b, shared, role, params, P, Q, W, C, T, tdead, R, tstart, tcount, qbuf,
                       pbuf)
