"""Mesh simplification by edge collapse: quadric (Garland–Heckbert), Melax and random.

Works on ``positions`` (n, 3) float64 and ``triangles`` (m, 3) int32 (counter-clockwise) and
returns a smaller mesh plus ``birth_vertex``, the input vertex each output vertex continues, so
colours and intensities follow with ``colors[birth_vertex]`` (no attribute is blended).

One driver runs all three methods. Candidate edges sit in a binary min-heap keyed by the
method's cost; an entry stores the *versions* of its two endpoints and is stale (skipped when
popped) once either endpoint has changed, so nothing is ever removed from the middle of the
heap (the "lazy deletion" of meshoptimizer and Blender's Decimate). Every popped collapse is
checked again against the current mesh before it is applied:

* topology: the link condition (the endpoints share exactly the vertices opposite the edge),
  no two faces left on the same three vertices, an interior edge between two boundary
  vertices is never collapsed (that would pinch the surface into a bow-tie);
* geometry: no face around the moved vertex turns by more than ``MAX_FLIP_ANGLE`` or
  becomes degenerate (no normal flips, no fold-overs);
* constraints: locked vertices never move, vertices on non-manifold edges are locked (the
  non-manifold part is left alone, and no collapse takes a face from such an edge), a vertex
  where several fans touch is split into one vertex per fan first (quadric, ``_split_fans``;
  Melax and random lock it), and with ``keep_boundary`` a border vertex moves
  only along the border (quadric: border planes keep it near the border line; Melax and
  random: it lands on its border neighbour), so holes neither grow nor close;
* ``max_error``: no collapse whose quadric error exceeds it.

In the quadric heap, a collapse costs ``SPAN_WEIGHT`` times its span error more (how far the
edges it leaves stray from the surface between their ends, see ``_span_error``), and one that
turns a face by more than ``TURN_ANGLE`` costs ``TURN_PENALTY`` times as much (both applied
lazily when it is popped: it goes back with the raised cost unless it is still the cheapest).
By default holes too small to survive the target are closed first (``close_holes="auto"``).

Costs, one function per method with the same shape (``a, b -> cost, keep, remove, p``):

* ``quadric``: ``Q_a + Q_b`` at the optimal point (a 3x3 solve), falling back to the best of
  the endpoints and the midpoint when that point is ill-defined; plus, when colours are given,
  ``color_weight^2 * W * |c_a - c_b|^2`` (W = the quadric's plane weight), so edges across a
  colour border are collapsed last and the scan colours do not smear.
* ``melax``: ``|a - b| * (sqrt(max_f min_n (1 - n_f . n_n) / 2) + MELAX_CURVATURE_FLOOR)``
  over the faces f around the removed vertex and the faces n on the edge, collapsing into the
  other endpoint (Melax 1998, with the square root: see ``_edge_cost``); along a border the
  bend of the border counts as curvature too, at ``MELAX_BORDER_BEND`` of its weight.
* ``random``: the seed paper's method: visit vertices in random order and collapse each into a
  random neighbour (the next neighbour when a check fails).

The heap loop is a numba kernel over flat arrays (one sequential priority queue cannot be
vectorised; a pass-based numpy driver was an order of magnitude off the speed goal of 2 M faces
in about the time of fast-simplification). On big meshes the quadric and Melax methods first run
numba passes (every vertex proposes its cheapest edge, proposals applied cheapest first, see
``_pass_candidates``) and keeps the heap for the last part, where order matters most. The
passes use every core: the proposals are costed in one block of vertices per thread, and
applied in ranges of vertices whose collapses cannot touch each other
(``_pass_apply_blocks``); the heap is sequential.
Positions are rescaled to a unit box inside, as meshoptimizer does, so thresholds do not
depend on units.

References: M. Garland, P. Heckbert, "Surface simplification using quadric error metrics",
SIGGRAPH 1997; S. Melax, "A simple, fast and effective polygon reduction algorithm", Game
Developer 1998; T. Dey et al., "Topology preserving edge contraction", 1999 (link condition);
A. Kapoulkine, meshoptimizer ``simplifier.cpp``.
"""

from __future__ import annotations

import math

import numpy as np

from . import mesh as meshutil
from .holes import boundary_loops, close_small_holes
from .quadric import (BOUNDARY_WEIGHT, borrow, boundary_quadrics, face_quadrics,
                      get_num_threads, njit, optimal_point, prange, quadric_error,
                      triangle_normal)

METHODS = ("quadric", "melax", "random")
_QUADRIC, _MELAX, _RANDOM = 0, 1, 2

#: Melax cost: edge length times (sin of half the bend + this), see ``_edge_cost``
MELAX_CURVATURE_FLOOR = 0.25
#: Melax: weight of a border's own bend against a bend of the surface, see ``_edge_cost``
MELAX_BORDER_BEND = 0.5

#: quadric heap stage: a collapse that turns a face normal by more than ``TURN_ANGLE`` degrees
#: costs ``TURN_PENALTY`` times as much (0: off), so that among nearly equal costs the
#: collapses that keep the surface's orientation go first; not on border vertices, whose border
#: planes already hold them. Measured (tests/bench/bench_simplify.py): bunny at 1 % 1.904e-3 ->
#: 1.794e-3 RMS, pump scan at 10 % 1.967e-4 -> 1.957e-4, torus unchanged; 45 degrees or a
#: factor of 4 gained less, and on border vertices it cost the pump scan at 1 % 19 %. Melax
#: does without: its cost is already the bend, and the penalty made it worse everywhere
#: (Melax/random RMS, pump at 1 % 0.535 -> 0.545, bunny at 1 % 0.325 -> 0.336)
TURN_ANGLE = 30.0
TURN_PENALTY = 2.0
#: quadric heap: weight of ``_span_error`` added to a collapse's cost (0: off; applied lazily
#: when popped, like the turn penalty). On the 300 k-point demo at 1 % with small holes closed
#: (scored against the theatre, addon.core.demo.score_mesh): RMS 108 mm (off) -> 51 (1) -> 39
#: (4) -> 36 (16) -> 33 (32) -> 31.8 (64) -> 35.8 (256) -> 43.8 mm (1024); at 10 % 11.2 ->
#: 9.7 mm (unsimplified 9.4). With the fans split (``_split_fans``) and the span weighed in
#: the passes too, 25.2 mm (2.68x) there and 25.4 mm on the fused mesh (4.4 mm unsimplified:
#: 5.8x). Off by default for now: on, it weighs the border planes too (an edge from a border
#: vertex inward strays from them by design), so on a flat patch split into two colours more
#: faces straddle the colours (test_colours_are_kept_sharp: 0.206 against the bound 0.147);
#: leaving out the edges with a border end passes that test but loses most of the gain (60.6
#: and 72.4 mm). A border quadric kept apart from the face quadric would tell them apart
SPAN_WEIGHT = 0.0
#: ``close_holes="auto"``: see ``auto_hole_edges``
AUTO_HOLE_FACTOR = 3.0
AUTO_HOLE_MAX_EDGES = 64

#: largest turn of a face normal a collapse may cause (degrees)
MAX_FLIP_ANGLE = 89.0

_INF = np.inf
#: the span error (when ``SPAN_WEIGHT`` is on) also weighs in the passes: a proposal that
#: it makes dearer than the pass's error goal waits for a later pass
SPAN_IN_PASSES = True
#: rows of the ``lim`` array of the checks (see ``_collapse_turn``)
_L_MIN_COS, _L_MAX_ERR2 = 0, 1
_N_LIMITS = 2
#: what ``_collapse_turn`` returns for a collapse that may not be made (below any cosine)
_REJECTED = -2.0

#: quadric and Melax run passes (see ``_pass_candidates``) while more faces than this are
#: left, and more than ``PASS_UNTIL`` times the target; the exact heap does the rest
PASS_SWITCH_FACES = 100_000
PASS_UNTIL = 1.25
#: a pass accepts proposals up to ``PASS_ERROR_FACTOR`` times the cost of the proposal at
#: ``PASS_SHARE`` of the sorted list (each collapse blocks several neighbouring proposals)
PASS_SHARE = 1.0
PASS_ERROR_FACTOR = 1.5
#: no pass for fewer collapses than this share of the proposals (the heap does them)
PASS_MIN_SHARE = 0.15
#: passes apply their proposals by cost rounded to this many steps per doubling (first pass,
#: later passes), and in vertex order within a step: strict cost order jumps around memory (a
#: cache miss per face read), vertex order follows the input's locality. On the 2 M torus to
#: 10 % two steps in the later passes cut 0.4 s for +0.2 % RMS; one step there too raised the
#: Hausdorff distance by 12 % (0 turns rounding off)
PASS_STEPS_PER_OCTAVE = 1
PASS_STEPS_LATER = 2
#: the first pass shuffles the vertex order inside runs of 2**PASS_SHUFFLE_BITS consecutive
#: indices (see ``_shuffled_runs``; 0: plain vertex order). On a mesh numbered row by row (a
#: scanner grid, a parametric surface) plain order collapses in a regular pattern, the same
#: edge direction all along a row and the rows in step, and every later pass builds on that.
#: Measured on the 2 M torus (tests/bench/bench_simplify.py): RMS at 10 % 3.720e-6 ->
#: 3.619e-6 (Decimate 3.679e-6), at 1 % 3.352e-5 -> 3.339e-5, time +0.1 s; pump scan within
#: +-1 % (with close_holes=16 at 1 % +4 %, still 0.72 of Decimate's). Shuffling in the later
#: passes too gave 3.61e-6 but 25 % more time (an irregular order packs fewer collapses into
#: a pass); a random order over the whole mesh loses the memory locality
PASS_SHUFFLE_BITS = 4
#: passes apply their proposals in this many ranges of vertices at once (see
#: ``_pass_apply_blocks``); fixed, not the thread count, so results match on every machine
PASS_BLOCKS = 8


class SimplifyCancelled(Exception):
    """Raised when the ``progress`` callback asks to stop; the input is left untouched."""


# --------------------------------------------------------------------------- small kernels

@njit(cache=True, error_model="numpy")
def _build_refs(T, n):
    """CSR vertex -> triangles: ``R[tstart[v]:tstart[v] + tcount[v]]`` (counting sort)."""
    m = T.shape[0]
    tcount = np.zeros(n, np.int64)
    for t in range(m):
        for c in range(3):
            tcount[T[t, c]] += 1
    tstart = np.zeros(n, np.int64)
    acc = 0
    for v in range(n):
        tstart[v] = acc
        acc += tcount[v]
    # twice the space so collapses can append new lists before a compaction is needed
    R = np.empty(max(2 * acc, 16), np.int64)
    fill = tstart.copy()
    for t in range(m):
        for c in range(3):
            v = T[t, c]
            R[fill[v]] = t
            fill[v] += 1
    return R, tstart, tcount, acc


@njit(cache=True, error_model="numpy")
def _face_normals(P, T):
    """Unnormalised face normals (twice the area vector), (m, 3) float64."""
    N = np.empty((T.shape[0], 3))
    for t in range(T.shape[0]):
        N[t, 0], N[t, 1], N[t, 2] = triangle_normal(P, T, t)
    return N


@njit(cache=True, error_model="numpy")
def _has(T, t, v):
    return T[t, 0] == v or T[t, 1] == v or T[t, 2] == v


@njit(cache=True, error_model="numpy")
def _topology(T, n, R, tstart, tcount):
    """Boundary and non-manifold classification.

    Returns ``is_boundary`` (n,) bool, ``bad`` (n,) bool (vertex on a non-manifold or
    inconsistently oriented edge, or a vertex whose faces form several fans), ``fans`` (n,)
    bool (of those, the vertices whose edges are all manifold: several fans touching at one
    vertex, see :func:`_split_fans`) and the directed boundary edges
    ``(edge_tri, edge_a, edge_b)``.
    """
    T, R, tstart, tcount = borrow(T), borrow(R), borrow(tstart), borrow(tcount)
    m = T.shape[0]
    n_boundary = np.zeros(n, np.int64)
    bad = np.zeros(n, np.bool_)
    is_edge_b = np.zeros(3 * m, np.bool_)
    for t in range(m):
        for c in range(3):
            a = T[t, c]
            b = T[t, (c + 1) % 3]
            same = 0
            directed = 0
            for i in range(tstart[a], tstart[a] + tcount[a]):
                s = R[i]
                for k in range(3):
                    if T[s, k] == a:
                        if T[s, (k + 1) % 3] == b:
                            same += 1
                            directed += 1
                        elif T[s, (k + 2) % 3] == b:
                            same += 1
            if same == 1:
                is_edge_b[3 * t + c] = True
                n_boundary[a] += 1
                n_boundary[b] += 1
            elif same > 2 or directed > 1:
                bad[a] = True
                bad[b] = True
    edge_bad = bad.copy()
    # a manifold vertex has one fan: E == F inside, E == F + 1 and two border edges on a border
    mark = np.full(n, -1, np.int64)
    for v in range(n):
        f = tcount[v]
        if f == 0:
            continue
        e = 0
        for i in range(tstart[v], tstart[v] + f):
            s = R[i]
            for k in range(3):
                w = T[s, k]
                if w != v and mark[w] != v:
                    mark[w] = v
                    e += 1
        nb = n_boundary[v]
        if not ((nb == 0 and e == f) or (nb == 2 and e == f + 1)):
            bad[v] = True
    k = 0
    for h in range(3 * m):
        if is_edge_b[h]:
            k += 1
    edge_tri = np.empty(k, np.int64)
    edge_a = np.empty(k, np.int64)
    edge_b = np.empty(k, np.int64)
    k = 0
    for h in range(3 * m):
        if is_edge_b[h]:
            t = h // 3
            c = h % 3
            edge_tri[k] = t
            edge_a[k] = T[t, c]
            edge_b[k] = T[t, (c + 1) % 3]
            k += 1
    return n_boundary > 0, bad, bad & ~edge_bad, edge_tri, edge_a, edge_b


@njit(cache=True, error_model="numpy")
def _split_fans(T, n, R, tstart, tcount, fans):
    """Give every fan of a vertex flagged in ``fans`` but its first a vertex of its own.

    Scans, fused ones above all, have thousands of vertices where two patches touch at a
    point (a bow-tie). Such a vertex is not manifold, so it is locked, and every locked vertex
    keeps about two faces: on the 300 k-point demo's fused mesh its 2,214 of them alone held
    the 4,430 faces of a 1 % target, so the rest of the surface was starved into slivers
    (282 mm RMS against the theatre; split, 94 mm). Split, each fan is an ordinary border.
    ``T`` (m, 3) int64 is rewritten in place (the corners of the later fans get the new
    vertices ``n, n + 1, ...``); returns ``origin`` (k,) int64, the vertex each new one copies.
    """
    m = T.shape[0]
    owner = np.full(m, -1, np.int64)
    stack = np.empty(m, np.int64)
    total = 0
    for v in range(n):
        if fans[v]:
            total += tcount[v]
    origin = np.empty(total, np.int64)
    extra = 0
    for v in range(n):
        if not fans[v]:
            continue
        lo, hi = tstart[v], tstart[v] + tcount[v]
        fan = 0
        for i in range(lo, hi):
            f0 = R[i]
            if owner[f0] == v:
                continue
            # the faces around v reached from f0 across edges (v, w)
            new = v if fan == 0 else n + extra
            owner[f0] = v
            top = 0
            stack[top] = f0
            top += 1
            while top > 0:
                top -= 1
                f = stack[top]
                for j in range(lo, hi):
                    g = R[j]
                    if owner[g] == v:
                        continue
                    joined = False
                    for c in range(3):
                        w = T[f, c]
                        if w != v and w != new and _has(T, g, w):
                            joined = True
                    if joined:
                        owner[g] = v
                        stack[top] = g
                        top += 1
                if new != v:
                    for c in range(3):
                        if T[f, c] == v:
                            T[f, c] = new
            if fan > 0:
                origin[extra] = v
                extra += 1
            fan += 1
    return origin[:extra]


@njit(cache=True, error_model="numpy")
def _ring(v, T, tdead, R, tstart, tcount, mark, stamp, buf):
    """Distinct neighbours of ``v`` into ``buf``; returns their count. ``stamp`` must be new."""
    k = 0
    for i in range(tstart[v], tstart[v] + tcount[v]):
        t = R[i]
        if tdead[t]:
            continue
        for c in range(3):
            w = T[t, c]
            if w != v and mark[w] != stamp:
                mark[w] = stamp
                buf[k] = w
                k += 1
    return k


@njit(cache=True, error_model="numpy")
def _shared(a, b, T, tdead, R, tstart, tcount):
    """Number of live faces holding both ``a`` and ``b`` (0: no edge, 1: border, 2: inside)."""
    s = 0
    for i in range(tstart[a], tstart[a] + tcount[a]):
        t = R[i]
        if not tdead[t] and _has(T, t, b):
            s += 1
    return s


@njit(cache=True, error_model="numpy")
def _normal(P, T, t, v, px, py, pz):
    """Unnormalised normal of face ``t`` with vertex ``v`` placed at (px, py, pz)."""
    i0, i1, i2 = T[t, 0], T[t, 1], T[t, 2]
    x0, y0, z0 = P[i0, 0], P[i0, 1], P[i0, 2]
    x1, y1, z1 = P[i1, 0], P[i1, 1], P[i1, 2]
    x2, y2, z2 = P[i2, 0], P[i2, 1], P[i2, 2]
    if i0 == v:
        x0, y0, z0 = px, py, pz
    elif i1 == v:
        x1, y1, z1 = px, py, pz
    elif i2 == v:
        x2, y2, z2 = px, py, pz
    ux, uy, uz = x1 - x0, y1 - y0, z1 - z0
    wx, wy, wz = x2 - x0, y2 - y0, z2 - z0
    return uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx


@njit(cache=True, error_model="numpy")
def _roles(a, b, shared, locked, bnd, keep_boundary, method):
    """Which endpoint may go: 0 neither, 1 either (free placement), 2 only ``a``, 3 only ``b``."""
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
def _edge_cost(a, b, method, P, Q, W, C, color_w2, T, tdead, R, tstart, tcount, locked, bnd,
               keep_boundary, qbuf, pbuf):
    """Cost of collapsing edge (a, b). Returns ``(cost, keep, remove)``; the new position of
    ``keep`` is written to ``pbuf``. ``cost`` is inf when the edge may not collapse."""
    shared = _shared(a, b, T, tdead, R, tstart, tcount)
    role = _roles(a, b, shared, locked, bnd, keep_boundary, method)
    if role == 0:
        return _INF, -1, -1
    if method == 0:
        for k in range(10):
            qbuf[k] = Q[a, k] + Q[b, k]
        if role == 2 or role == 3:
            keep = b if role == 2 else a
            pbuf[0], pbuf[1], pbuf[2] = P[keep, 0], P[keep, 1], P[keep, 2]
            cost = quadric_error(qbuf, pbuf[0], pbuf[1], pbuf[2])
        else:
            # candidates: the optimum (when well defined and near the edge), both ends, midpoint
            ex, ey, ez = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
            elen2 = ex * ex + ey * ey + ez * ez
            mx, my, mz = 0.5 * (P[a, 0] + P[b, 0]), 0.5 * (P[a, 1] + P[b, 1]), 0.5 * (P[a, 2] + P[b, 2])
            best = quadric_error(qbuf, mx, my, mz)
            bx, by, bz = mx, my, mz
            e = quadric_error(qbuf, P[a, 0], P[a, 1], P[a, 2])
            if e < best:
                best, bx, by, bz = e, P[a, 0], P[a, 1], P[a, 2]
            e = quadric_error(qbuf, P[b, 0], P[b, 1], P[b, 2])
            if e < best:
                best, bx, by, bz = e, P[b, 0], P[b, 1], P[b, 2]
            if optimal_point(qbuf, pbuf):
                dx, dy, dz = pbuf[0] - mx, pbuf[1] - my, pbuf[2] - mz
                # an optimum far from the edge comes from a nearly singular system
                if dx * dx + dy * dy + dz * dz <= 4.0 * elen2:
                    e = quadric_error(qbuf, pbuf[0], pbuf[1], pbuf[2])
                    if e < best:
                        best, bx, by, bz = e, pbuf[0], pbuf[1], pbuf[2]
            pbuf[0], pbuf[1], pbuf[2] = bx, by, bz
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
        return cost, keep, remove
    # Melax: directed cost, the removed vertex goes onto the kept one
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
            # at MELAX_BORDER_BEND of a surface bend: a border vertex that goes shifts the edge
            # of the surface within the surface, which moves only a strip along the border
            # away from the input, while a bend across the surface moves the whole patch.
            # Scan borders are jagged (dropouts on the scanner grid), so at full weight Melax
            # kept them and spent the face budget there (Melax/random RMS, pump at 1 %: 0.535
            # -> 0.409; at 10 % 0.315 -> 0.325; bunny at 1 % 0.325 -> 0.330; weights 0.25,
            # 0.39, 0.63 gave 0.488, 0.435, 0.429 at 1 %)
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
                        bend = (MELAX_BORDER_BEND ** 2
                                * 0.5 * (1.0 - (ox * ex + oy * ey + oz * ez) / ol))
                        if bend > curv:
                            curv = bend
        # Melax's curvature (1 - cos) / 2 is sin^2 of half the bend; a vertex moved a length
        # L across a bend deviates from the surface by about L sin(bend / 2), so the square
        # root makes the cost that distance (Melax/random RMS, pump scan at 1 %: 0.567 ->
        # 0.545; at 10 % 0.342 -> 0.324; bunny at 10 % 0.252 -> 0.220).
        # A floor under it: on flat and gently curved parts pure Melax costs all edges about
        # the same (zero) and collapses them in any order, leaving uneven triangles; with the
        # floor, short edges go first there (pump at 1 %: 0.93 -> 0.60 of random's when it came
        # in; 0.1 and 0.5 with the square root gave 0.634 and 0.565)
        cost = elen * (math.sqrt(curv) + MELAX_CURVATURE_FLOOR)
        if cost < best:
            best = cost
            keep = k
    if keep < 0:
        return _INF, -1, -1
    pbuf[0], pbuf[1], pbuf[2] = P[keep, 0], P[keep, 1], P[keep, 2]
    return best, keep, (b if keep == a else a)


@njit(cache=True, error_model="numpy")
def _collapse_turn(r, k, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount, mark2, stamp2,
                   buf, buf2, mark, stamp, lim, qbuf):
    """Checks a collapse of ``r`` into ``k`` placed at (px, py, pz) against the current mesh.

    ``lim`` (2,) float64: the cosine of the largest turn of a face, the squared error bound.
    Returns ``_REJECTED`` when it may not be made, else the smallest cosine between a face's
    normal before and after it, over the faces that stay (1.0: nothing turns)."""
    min_cos, max_err2 = lim[_L_MIN_COS], lim[_L_MAX_ERR2]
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
    # no two faces may end on the same vertices (a tetrahedron collapsing onto itself)
    for i in range(tstart[r], tstart[r] + tcount[r]):
        t = R[i]
        if tdead[t] or _has(T, t, k):
            continue
        a = -1
        b = -1
        for c in range(3):
            if T[t, c] != r:
                if a < 0:
                    a = T[t, c]
                else:
                    b = T[t, c]
        for j in range(tstart[k], tstart[k] + tcount[k]):
            s = R[j]
            if not tdead[s] and not _has(T, s, r) and _has(T, s, a) and _has(T, s, b):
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


@njit(cache=True, error_model="numpy")
def _copy_live(src, start, count, tdead, dst, used):
    """Append the live faces of ``src[start:start + count]`` to ``dst`` from ``used`` on;
    returns the new fill. ``dst`` may be ``src`` when the copy lands past the read range."""
    for i in range(start, start + count):
        t = src[i]
        if not tdead[t]:
            dst[used] = t
            used += 1
    return used


@njit(cache=True, error_model="numpy")
def _compact_refs(R, tstart, tcount, vdead, tdead, extra):
    """Rewrite the vertex -> face lists without dead faces; returns the new array and fill."""
    total = 0
    n = tstart.shape[0]
    for v in range(n):
        if vdead[v]:
            continue
        for i in range(tstart[v], tstart[v] + tcount[v]):
            if not tdead[R[i]]:
                total += 1
    cap = max(R.shape[0], 2 * (total + extra) + 16)
    R2 = np.empty(cap, np.int64)
    used = 0
    for v in range(n):
        if vdead[v]:
            tcount[v] = 0
            continue
        start = used
        used = _copy_live(R, tstart[v], tcount[v], tdead, R2, used)
        tstart[v] = start
        tcount[v] = used - start
    return R2, used


@njit(cache=True, error_model="numpy")
def _collapse(r, k, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd, moved, R, tstart, tcount,
              state):
    """Move ``k`` to p, merge ``r`` into it and drop the faces on the edge.

    ::

              o                 o
             / \\               / \\
            /   \\             /   \\
        ---r-----k---   ->  ---k'---        faces (r, k, *) vanish, faces of r now use k
            \\   /             \\   /
             \\ /               \\ /
              o                 o

    Returns the (possibly reallocated) face-list array ``R``.
    """
    if px != P[k, 0] or py != P[k, 1] or pz != P[k, 2]:
        moved[k] = True  # unmoved vertices are handed back with their exact input coordinates
    P[k, 0], P[k, 1], P[k, 2] = px, py, pz
    for j in range(10):
        Q[k, j] += Q[r, j]
    W[k] += W[r]
    bnd[k] = bnd[k] or bnd[r]
    for i in range(tstart[r], tstart[r] + tcount[r]):
        t = R[i]
        if tdead[t]:
            continue
        if _has(T, t, k):
            tdead[t] = True
            state[2] -= 1
        else:
            for c in range(3):
                if T[t, c] == r:
                    T[t, c] = k
    # k's new face list, appended at the end of R: its live faces, then r's
    need = tcount[k] + tcount[r]
    r_faces = R
    r_start, r_count = tstart[r], tcount[r]
    if state[0] + need > R.shape[0]:
        # full: compact first; r is skipped (marked dead), so its list is read from the old array
        vdead[r] = True
        R, state[0] = _compact_refs(R, tstart, tcount, vdead, tdead, need)
    used = state[0]
    start = used
    used = _copy_live(R, tstart[k], tcount[k], tdead, R, used)
    used = _copy_live(r_faces, r_start, r_count, tdead, R, used)
    tstart[k] = start
    tcount[k] = used - start
    state[0] = used
    tcount[r] = 0
    vdead[r] = True
    version[k] += 1
    version[r] += 1
    state[4] += 1
    return R


# --------------------------------------------------------------------------- heap
#
# A 4-ary min-heap of (cost, slot) rows, 16 bytes each, so the four children of a node share
# one cache line; the edge itself (a, b and their versions at push time) sits in the pool row
# ``slot`` (E), and free pool rows are kept on a stack (F). The heap and pool have the same
# capacity, so a free row exists whenever the heap has room.

@njit(cache=True, error_model="numpy")
def _sift_down(H, i, size):
    key = H[i, 0]
    slot = H[i, 1]
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        best = c
        bk = H[c, 0]
        for j in range(c + 1, min(c + 4, size)):
            if H[j, 0] < bk:
                best = j
                bk = H[j, 0]
        if bk >= key:
            break
        H[i, 0] = bk
        H[i, 1] = H[best, 1]
        i = best
    H[i, 0] = key
    H[i, 1] = slot


@njit(cache=True, error_model="numpy")
def _sift_up(H, i):
    key = H[i, 0]
    slot = H[i, 1]
    while i > 0:
        parent = (i - 1) // 4
        if H[parent, 0] <= key:
            break
        H[i, 0] = H[parent, 0]
        H[i, 1] = H[parent, 1]
        i = parent
    H[i, 0] = key
    H[i, 1] = slot


@njit(cache=True, error_model="numpy")
def _new_heap(cap):
    cap = max(cap, 16)
    H = np.empty((cap, 2), np.float64)
    E = np.empty((cap, 4), np.int64)
    F = np.arange(cap - 1, -1, -1).astype(np.int64)
    return H, E, F


@njit(cache=True, error_model="numpy")
def _stale(E, slot, version, vdead):
    a = E[slot, 0]
    b = E[slot, 1]
    return vdead[a] or vdead[b] or version[a] != E[slot, 2] or version[b] != E[slot, 3]


@njit(cache=True, error_model="numpy")
def _push(H, E, F, state, a, b, cost, version, vdead):
    """Push edge (a, b); drops stale entries or grows the heap when full. Returns (H, E, F)."""
    size = state[1]
    if size >= H.shape[0]:
        k = 0
        for i in range(size):
            slot = int(H[i, 1])
            if _stale(E, slot, version, vdead):
                F[state[7]] = slot
                state[7] += 1
            else:
                H[k, 0] = H[i, 0]
                H[k, 1] = H[i, 1]
                k += 1
        for i in range((k - 2) // 4, -1, -1):
            _sift_down(H, i, k)
        size = k
        if size > H.shape[0] // 2:
            cap = H.shape[0]
            H2 = np.empty((2 * cap, 2), np.float64)
            E2 = np.empty((2 * cap, 4), np.int64)
            F2 = np.empty(2 * cap, np.int64)
            H2[:size] = H[:size]
            E2[:cap] = E
            nf = state[7]
            F2[:nf] = F[:nf]
            for j in range(cap):
                F2[nf + j] = 2 * cap - 1 - j
            state[7] = nf + cap
            H, E, F = H2, E2, F2
    state[7] -= 1
    slot = F[state[7]]
    E[slot, 0] = a
    E[slot, 1] = b
    E[slot, 2] = version[a]
    E[slot, 3] = version[b]
    H[size, 0] = cost
    H[size, 1] = slot
    _sift_up(H, size)
    state[1] = size + 1
    return H, E, F


@njit(cache=True, error_model="numpy", parallel=True)
def _all_edge_costs(method, P, Q, W, C, color_w2, T, tdead, vdead, R, tstart, tcount, locked,
                    bnd, keep_boundary, blocks):
    """Cost of every live edge, each once from its lower endpoint, on all threads.

    Returns ``(start, cost, other)``: the edges of vertex v are ``(v, other[j])`` for j in
    ``start[v]:start[v + 1]`` with ``other[j] >= 0`` ((n + 1,) int64, (s,) float64 and int64;
    a vertex gets as many slots as it could have neighbours, twice its faces)."""
    P, Q, W, C, T, tdead, vdead = (borrow(P), borrow(Q), borrow(W), borrow(C), borrow(T),
                                   borrow(tdead), borrow(vdead))
    R, tstart, tcount, locked, bnd = (borrow(R), borrow(tstart), borrow(tcount),
                                      borrow(locked), borrow(bnd))
    n = P.shape[0]
    start = np.empty(n + 1, np.int64)
    acc = 0
    for v in range(n):
        start[v] = acc
        if not vdead[v]:
            acc += 2 * tcount[v]
    start[n] = acc
    cost = np.empty(acc)
    other = np.full(acc, -1, np.int64)
    for block in prange(blocks):
        mark = np.full(n, -1, np.int64)
        buf = np.empty(n + 1, np.int64)
        qbuf = np.empty(10)
        pbuf = np.empty(3)
        for v in range(block * n // blocks, (block + 1) * n // blocks):
            if vdead[v] or tcount[v] == 0:
                continue
            j = start[v]
            nv = _ring(v, T, tdead, R, tstart, tcount, mark, v, buf)
            for i in range(nv):
                w = buf[i]
                if w < v:
                    continue
                c, keep, remove = _edge_cost(v, w, method, P, Q, W, C, color_w2, T, tdead, R,
                                             tstart, tcount, locked, bnd, keep_boundary, qbuf,
                                             pbuf)
                if c < _INF:
                    cost[j] = c
                    other[j] = w
                    j += 1
    return start, cost, other


@njit(cache=True, error_model="numpy")
def _fill_heap(H, E, F, state, method, P, Q, W, C, color_w2, T, tdead, vdead, version, R, tstart,
               tcount, locked, bnd, keep_boundary, blocks):
    """(Re)build the heap from every live edge (costed by :func:`_all_edge_costs` in
    ``blocks`` blocks of vertices)."""
    start, costs, others = _all_edge_costs(method, P, Q, W, C, color_w2, T, tdead, vdead, R,
                                           tstart, tcount, locked, bnd, keep_boundary, blocks)
    n = P.shape[0]
    # everything in the heap is dropped: all pool rows become free
    cap = H.shape[0]
    for j in range(cap):
        F[j] = cap - 1 - j
    state[7] = cap
    size = 0
    for v in range(n):
        for j in range(start[v], start[v + 1]):
            w = others[j]
            if w < 0:
                break
            if size >= H.shape[0]:
                H2, E2, F2 = _new_heap(2 * H.shape[0])
                H2[:size] = H[:size]
                E2[:H.shape[0]] = E
                H, E, F = H2, E2, F2
                # rows [0, size) are taken: free only the new ones
                state[7] = H.shape[0] - size
                for k in range(state[7]):
                    F[k] = H.shape[0] - 1 - k
            state[7] -= 1
            slot = F[state[7]]
            E[slot, 0] = v
            E[slot, 1] = w
            E[slot, 2] = version[v]
            E[slot, 3] = version[w]
            H[size, 0] = costs[j]
            H[size, 1] = slot
            size += 1
    for i in range((size - 2) // 4, -1, -1):
        _sift_down(H, i, size)
    state[1] = size
    return H, E, F


@njit(cache=True, error_model="numpy")
def _heap_steps(budget, target, method, P, Q, W, C, color_w2, T, N0, tdead, vdead, version, moved, R,
                tstart, tcount, locked, bnd, keep_boundary, H, E, F, state, mark, mark2, buf, buf2,
                buf3, qbuf, pbuf, lim, blocks, turn_cos, turn_penalty, span_weight):
    """Pop up to ``budget`` heap entries. ``state``: [refs fill, heap size, live faces, stamp,
    collapses, collapses at the last heap build, finished flag, free pool rows].
    Returns (R, H, E, F)."""
    Rown = R  # reallocated by _collapse and returned: never borrowed
    R = borrow(Rown)
    P, Q, W, C = borrow(P), borrow(Q), borrow(W), borrow(C)
    T, tdead, vdead, version = borrow(T), borrow(tdead), borrow(vdead), borrow(version)
    tstart, tcount, locked, bnd = borrow(tstart), borrow(tcount), borrow(locked), borrow(bnd)
    state, mark, buf, qbuf = borrow(state), borrow(mark), borrow(buf), borrow(qbuf)
    pbuf, N0, moved, mark2 = borrow(pbuf), borrow(N0), borrow(moved), borrow(mark2)
    buf2, buf3 = borrow(buf2), borrow(buf3)
    steps = 0
    while steps < budget:
        if state[2] <= target:
            state[6] = 1
            break
        if state[1] == 0:
            # the heap ran dry: edges rejected earlier may be valid now; rebuild while it helps
            if state[4] == state[5]:
                state[6] = 1
                break
            state[5] = state[4]
            H, E, F = _fill_heap(H, E, F, state, method, P, Q, W, C, color_w2, T, tdead, vdead,
                                version, R, tstart, tcount, locked, bnd, keep_boundary, blocks)
            continue
        steps += 1
        slot = int(H[0, 1])
        key = H[0, 0]
        size = state[1] - 1
        H[0, 0] = H[size, 0]
        H[0, 1] = H[size, 1]
        state[1] = size
        _sift_down(H, 0, size)
        F[state[7]] = slot
        state[7] += 1
        if _stale(E, slot, version, vdead):
            continue
        a = E[slot, 0]
        b = E[slot, 1]
        cost, keep, remove = _edge_cost(a, b, method, P, Q, W, C, color_w2, T, tdead, R, tstart,
                                        tcount, locked, bnd, keep_boundary, qbuf, pbuf)
        if cost == _INF:
            continue
        px, py, pz = pbuf[0], pbuf[1], pbuf[2]
        state[3] += 2
        turn = _collapse_turn(remove, keep, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount,
                              mark2, state[3], buf, buf2, mark, state[3] - 1, lim,
                              qbuf)
        if turn == _REJECTED:
            continue
        if method == 0 and span_weight > 0.0:
            cost += span_weight * _span_error(remove, keep, px, py, pz, P, Q, W, T, tdead, R,
                                              tstart, tcount, qbuf)
        if method == 0 and turn_penalty > 0.0 and not (bnd[remove] or bnd[keep]):
            # evaluated lazily: the penalty only raises a cost, so an entry whose true cost is
            # above its key goes back with the true cost instead of collapsing now
            if turn < turn_cos:
                cost *= turn_penalty
        if method == 0 and (span_weight > 0.0 or turn_penalty > 0.0):
            if cost > key * (1.0 + 1e-9) + 1e-300:
                H, E, F = _push(H, E, F, state, a, b, cost, version, vdead)
                continue
        Rown = _collapse(remove, keep, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                      moved, Rown, tstart, tcount, state)
        R = borrow(Rown)
        # re-queue the edges whose cost changed: around k (quadric), and for Melax also the
        # edges around k's neighbours, whose face normals moved
        state[3] += 1
        nk = _ring(keep, T, tdead, R, tstart, tcount, mark, state[3], buf)
        if method == 1:
            for i in range(nk):
                version[buf[i]] += 1
        for i in range(nk):
            w = buf[i]
            cost, kk, rr = _edge_cost(keep, w, method, P, Q, W, C, color_w2, T, tdead, R, tstart,
                                      tcount, locked, bnd, keep_boundary, qbuf, pbuf)
            if cost < _INF:
                H, E, F = _push(H, E, F, state, keep, w, cost, version, vdead)
        if method == 1:
            for i in range(nk):
                w = buf[i]
                state[3] += 1
                nw = _ring(w, T, tdead, R, tstart, tcount, mark, state[3], buf3)
                for j in range(nw):
                    x = buf3[j]
                    if x == keep:
                        continue
                    cost, kk, rr = _edge_cost(w, x, method, P, Q, W, C, color_w2, T, tdead, R,
                                              tstart, tcount, locked, bnd, keep_boundary, qbuf,
                                              pbuf)
                    if cost < _INF:
                        H, E, F = _push(H, E, F, state, w, x, cost, version, vdead)
    return Rown, H, E, F


@njit(cache=True, error_model="numpy")
def _random_steps(order, picks, pos, budget, target, P, Q, W, T, N0, tdead, vdead, version, moved, R,
                  tstart, tcount, locked, bnd, keep_boundary, state, mark, mark2, buf, buf2,
                  buf3, qbuf, lim):
    """The seed paper's loop: for vertices ``order[pos:pos + budget]``, collapse each into a
    random neighbour (``picks`` in [0, 1) chooses where to start in its ring).
    Returns (R, new pos)."""
    Rown = R  # reallocated by _collapse and returned: never borrowed
    R = borrow(Rown)
    P, Q, W, T = borrow(P), borrow(Q), borrow(W), borrow(T)
    tdead, vdead, version, tstart = borrow(tdead), borrow(vdead), borrow(version), borrow(tstart)
    tcount, locked, bnd, state = borrow(tcount), borrow(locked), borrow(bnd), borrow(state)
    mark, buf, qbuf, N0 = borrow(mark), borrow(buf), borrow(qbuf), borrow(N0)
    moved, mark2, buf2, buf3 = borrow(moved), borrow(mark2), borrow(buf2), borrow(buf3)
    order, picks = borrow(order), borrow(picks)
    end = min(pos + budget, order.shape[0])
    i = pos
    while i < end:
        if state[2] <= target:
            state[6] = 1
            break
        u = order[i]
        pick = picks[i]
        i += 1
        if vdead[u] or tcount[u] == 0:
            continue
        state[3] += 1
        nu = _ring(u, T, tdead, R, tstart, tcount, mark, state[3], buf)
        if nu == 0:
            continue
        first = int(pick * nu)
        for j in range(nu):
            v = buf[(first + j) % nu]
            shared = _shared(u, v, T, tdead, R, tstart, tcount)
            role = _roles(u, v, shared, locked, bnd, keep_boundary, 2)
            if role != 1 and role != 2:
                continue
            state[3] += 2
            px, py, pz = P[v, 0], P[v, 1], P[v, 2]
            # u's ring stays in buf while the checks use buf2 and buf3
            if _collapse_turn(u, v, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount, mark2,
                              state[3], buf2, buf3, mark, state[3] - 1, lim,
                              qbuf) != _REJECTED:
                Rown = _collapse(u, v, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                              moved, Rown, tstart, tcount, state)
                R = borrow(Rown)
                break
    return Rown, i


# --------------------------------------------------------------------------- passes
#
# A global heap pays ~10 pops per collapse (every collapse leaves the old entries of both
# endpoints stale) and each pop walks a multi-megabyte heap: on 2 M faces that is memory bound
# and several times slower than fast-simplification. For the bulk of a big reduction the
# quadric method therefore runs passes (meshoptimizer's scheme): every live vertex proposes its
# cheapest edge, the proposals are sorted once, and the pass applies them cheapest first,
# skipping any whose endpoint already changed in this pass, up to an error goal. An edge whose
# endpoints are both untouched has exactly the cost it was sorted by (its two quadrics did not
# change) and every other check runs on the live mesh, so a pass differs from the heap only in
# not seeing the new, cheaper-than-later edges around a kept vertex until the next pass. The
# last part of the reduction, where order matters most, still runs on the exact heap.

@njit(cache=True, error_model="numpy", parallel=True)
def _pass_candidates(method, P, Q, W, C, color_w2, T, tdead, vdead, R, tstart, tcount, locked,
                     bnd, keep_boundary, best, other, bkeep, bpos, low_cost, low_from, ccost,
                     ca, cb, ckeep, cpos):
    """Cheapest collapsible edge of every live vertex into ``ccost, ca, cb``, with the vertex
    it keeps and that vertex's new position in ``ckeep, cpos``; returns the count.

    The edge costs are the bulk of a pass and independent, so they run on all threads: the
    vertices are cut into one contiguous block per thread and every edge is costed once, by
    the block of its lower endpoint. That endpoint keeps its cheapest (upper) edge in ``best,
    other, bkeep, bpos`` ((n,) float64, (n,) int64, (n,) int64, (n, 3) float64); the cheapest
    edge seen from below is kept per block in ``low_cost, low_from`` ((blocks, n) float64 and
    int64, no two threads write the same row) and merged afterwards. Ties go to the lower
    vertex, as a sequential scan would, so the result does not depend on the thread count.
    """
    P, Q, W, C, T, tdead, vdead = (borrow(P), borrow(Q), borrow(W), borrow(C), borrow(T),
                                   borrow(tdead), borrow(vdead))
    R, tstart, tcount, locked, bnd = (borrow(R), borrow(tstart), borrow(tcount),
                                      borrow(locked), borrow(bnd))
    best, other, bkeep, bpos = borrow(best), borrow(other), borrow(bkeep), borrow(bpos)
    low_cost, low_from = borrow(low_cost), borrow(low_from)
    ccost, ca, cb, ckeep, cpos = borrow(ccost), borrow(ca), borrow(cb), borrow(ckeep), borrow(cpos)
    n = P.shape[0]
    blocks = low_cost.shape[0]
    for block in prange(blocks):
        lo = block * n // blocks
        hi = (block + 1) * n // blocks
        mark = np.full(n, -1, np.int64)
        buf = np.empty(n + 1, np.int64)
        qbuf = np.empty(10)
        pbuf = np.empty(3)
        lc = low_cost[block]
        lf = low_from[block]
        for v in range(n):
            lc[v] = _INF
            lf[v] = -1
        for v in range(lo, hi):
            best[v] = _INF
            other[v] = -1
            if vdead[v] or tcount[v] == 0:
                continue
            nv = _ring(v, T, tdead, R, tstart, tcount, mark, v, buf)
            for i in range(nv):
                w = buf[i]
                if w < v:
                    continue  # each edge once, from its lower endpoint
                cost, keep, remove = _edge_cost(v, w, method, P, Q, W, C, color_w2, T, tdead,
                                                R, tstart, tcount, locked, bnd, keep_boundary,
                                                qbuf, pbuf)
                if cost < best[v]:
                    best[v] = cost
                    other[v] = w
                    bkeep[v] = keep
                    bpos[v, 0], bpos[v, 1], bpos[v, 2] = pbuf[0], pbuf[1], pbuf[2]
                if cost < lc[w]:
                    lc[w] = cost
                    lf[w] = v
    # merge: the cheapest edge from below (blocks in vertex order, so ties keep the lowest v),
    # then the vertex's own upper edges, which lose ties to it
    for v in prange(n):
        if vdead[v] or tcount[v] == 0:
            other[v] = -1
            continue
        cost = _INF
        frm = -1
        for block in range(blocks):
            if low_cost[block, v] < cost:
                cost = low_cost[block, v]
                frm = low_from[block, v]
        if frm >= 0 and cost <= best[v]:
            best[v] = cost
            other[v] = frm
            bkeep[v] = -2  # from below: keep and position are not at v
    k = 0
    redo = 0
    for v in range(n):
        w = other[v]
        if w < 0 or (w < v and other[w] == v):
            continue  # no edge, or the same edge already proposed by w
        ccost[k] = best[v]
        ca[k] = v
        cb[k] = w
        ckeep[k] = bkeep[v]
        if bkeep[v] == -2:
            # an edge from below that its lower endpoint did not propose: costed again
            # below so that the proposal carries its keep and position; low_from's first
            # row is free now and lists these proposals
            low_from[0, redo] = k
            redo += 1
        else:
            cpos[k, 0], cpos[k, 1], cpos[k, 2] = bpos[v, 0], bpos[v, 1], bpos[v, 2]
        k += 1
    for block in prange(blocks):
        qbuf = np.empty(10)
        pbuf = np.empty(3)
        for j in range(block * redo // blocks, (block + 1) * redo // blocks):
            i = low_from[0, j]
            cost, keep, remove = _edge_cost(cb[i], ca[i], method, P, Q, W, C, color_w2, T,
                                            tdead, R, tstart, tcount, locked, bnd,
                                            keep_boundary, qbuf, pbuf)
            ckeep[i] = keep
            cpos[i, 0], cpos[i, 1], cpos[i, 2] = pbuf[0], pbuf[1], pbuf[2]
    return k


@njit(cache=True, error_model="numpy")
def _pass_apply(order, ccost, ca, cb, ckeep, cpos, error_goal, goal, target, method, P, Q, W, C,
                color_w2, T, N0, tdead, vdead, version, moved, R, tstart, tcount, locked, bnd, keep_boundary,
                state, mark, mark2, touched, pass_id, buf, buf2, qbuf, pbuf, lim, span_weight):
    """Apply the sorted proposals ``order`` of one pass; returns (R, collapses made)."""
    Rown = R  # reallocated by _collapse and returned: never borrowed
    R = borrow(Rown)
    P, Q, W, C = borrow(P), borrow(Q), borrow(W), borrow(C)
    T, tdead, vdead, version = borrow(T), borrow(tdead), borrow(vdead), borrow(version)
    tstart, tcount, locked, bnd = borrow(tstart), borrow(tcount), borrow(locked), borrow(bnd)
    state, mark, buf, qbuf = borrow(state), borrow(mark), borrow(buf), borrow(qbuf)
    pbuf, N0, moved, mark2 = borrow(pbuf), borrow(N0), borrow(moved), borrow(mark2)
    buf2, touched, order, ccost = borrow(buf2), borrow(touched), borrow(order), borrow(ccost)
    ca, cb, ckeep, cpos = borrow(ca), borrow(cb), borrow(ckeep), borrow(cpos)
    made = 0
    for j in range(order.shape[0]):
        i = order[j]
        if ccost[i] > error_goal or made >= goal or state[2] <= target:
            break
        a = ca[i]
        b = cb[i]
        if vdead[a] or vdead[b] or touched[a] == pass_id or touched[b] == pass_id:
            continue
        # both ends are untouched in this pass, so their quadrics, positions, border flags and
        # shared faces are those the proposal saw: its cost, kept vertex and position still hold
        keep = ckeep[i]
        remove = b if keep == a else a
        px, py, pz = cpos[i, 0], cpos[i, 1], cpos[i, 2]
        state[3] += 2
        if _collapse_turn(remove, keep, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount,
                          mark2, state[3], buf, buf2, mark, state[3] - 1, lim,
                          qbuf) == _REJECTED:
            continue
        if span_weight > 0.0 and ccost[i] + span_weight * _span_error(
                remove, keep, px, py, pz, P, Q, W, T, tdead, R, tstart, tcount,
                qbuf) > error_goal:
            continue  # the span makes it dearer than this pass takes: a later pass sees it
        Rown = _collapse(remove, keep, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                      moved, Rown, tstart, tcount, state)
        R = borrow(Rown)
        touched[keep] = pass_id
        made += 1
    return Rown, made


@njit(cache=True, error_model="numpy")
def _inside(a, b, lo, hi, T, tdead, R, tstart, tcount):
    """True when every live face around ``a`` and ``b`` has all its vertices in [lo, hi)."""
    for d in range(2):
        v = a if d == 0 else b
        for i in range(tstart[v], tstart[v] + tcount[v]):
            t = R[i]
            if tdead[t]:
                continue
            for c in range(3):
                x = T[t, c]
                if x < lo or x >= hi:
                    return False
    return True


@njit(cache=True, error_model="numpy", parallel=True)
def _pass_apply_blocks(order, ccost, ca, cb, ckeep, cpos, error_goal, goal, P, Q, W, T, N0, tdead,
                       vdead, version, moved, R, tstart, tcount, bnd, state, mark, mark2, touched,
                       pass_id, lim, span_weight, blocks):
    """Apply the proposals ``order`` of one pass on all threads; returns (R, made, deferred).

    The vertices are cut into ``blocks`` ranges of indices (scans and most meshes number their
    vertices along the surface, so a range is a patch). A block applies, in the pass's order,
    the proposals whose every face around both ends lies inside its range: no other block
    reads or writes those faces and vertices, so the blocks run at the same time without
    locks. Each block appends face lists to its own stretch of ``R`` and stamps ``mark`` only
    at its own vertices. The others (across a seam, or when a block's share ``goal`` is spent)
    come back as ``deferred``, in order, for :func:`_pass_apply`. ``blocks`` is fixed (not the
    thread count), so the result is the same on every machine."""
    n = P.shape[0]
    # the proposals below the error goal, dealt to the block of their first vertex in order
    count = np.zeros(blocks + 1, np.int64)
    k = 0
    for j in range(order.shape[0]):
        i = order[j]
        if ccost[i] <= error_goal:
            count[ca[i] * blocks // n + 1] += 1
            k += 1
    for b in range(blocks):
        count[b + 1] += count[b]
    listed = np.empty(k, np.int64)
    fill = count[:blocks].copy()
    need = np.zeros(blocks + 1, np.int64)
    for j in range(order.shape[0]):
        i = order[j]
        if ccost[i] <= error_goal:
            b = ca[i] * blocks // n
            listed[fill[b]] = j
            fill[b] += 1
            need[b + 1] += tcount[ca[i]] + tcount[cb[i]]
    for b in range(blocks):
        need[b + 1] += need[b]
    # room in R for every block's appends, compacting first when short
    if state[0] + need[blocks] > R.shape[0]:
        R, state[0] = _compact_refs(R, tstart, tcount, vdead, tdead, need[blocks])
    base = state[0]
    quota = np.empty(blocks, np.int64)
    for b in range(blocks):
        quota[b] = goal * (count[b + 1] - count[b]) // max(k, 1)
    bstate = np.zeros((blocks, 8), np.int64)
    deferred_count = np.zeros(blocks, np.int64)
    deferred = np.empty(k, np.int64)
    stamp0 = state[3]
    for b in prange(blocks):
        lo = b * n // blocks
        hi = (b + 1) * n // blocks
        st = bstate[b]
        st[0] = base + need[b]
        st[3] = stamp0
        end = base + need[b + 1]
        buf = np.empty(hi - lo + 1, np.int64)
        buf2 = np.empty(hi - lo + 1, np.int64)
        qbuf = np.empty(10)
        made = 0
        nd = 0
        for j in range(count[b], count[b + 1]):
            i = order[listed[j]]
            if made >= quota[b]:
                break  # the block's share is done; the next pass sees the rest
            a = ca[i]
            o = cb[i]
            if o < lo or o >= hi or not _inside(a, o, lo, hi, T, tdead, R, tstart, tcount):
                deferred[count[b] + nd] = listed[j]
                nd += 1
                continue
            if vdead[a] or vdead[o] or touched[a] == pass_id or touched[o] == pass_id:
                continue
            keep = ckeep[i]
            remove = o if keep == a else a
            if st[0] + tcount[keep] + tcount[remove] > end:
                deferred[count[b] + nd] = listed[j]
                nd += 1
                continue
            st[3] += 2
            if _collapse_turn(remove, keep, cpos[i, 0], cpos[i, 1], cpos[i, 2], P, Q, W, T,
                              N0, tdead, R, tstart, tcount, mark2, st[3], buf, buf2, mark,
                              st[3] - 1, lim, qbuf) == _REJECTED:
                continue
            if span_weight > 0.0 and ccost[i] + span_weight * _span_error(
                    remove, keep, cpos[i, 0], cpos[i, 1], cpos[i, 2], P, Q, W, T, tdead, R,
                    tstart, tcount, qbuf) > error_goal:
                continue
            _collapse(remove, keep, cpos[i, 0], cpos[i, 1], cpos[i, 2], P, Q, W, T, tdead,
                      vdead, version, bnd, moved, R, tstart, tcount, st)
            touched[keep] = pass_id
            made += 1
        deferred_count[b] = nd
    made = 0
    for b in range(blocks):
        made += bstate[b, 4]
        state[2] += bstate[b, 2]  # faces removed (counted down from 0)
        state[4] += bstate[b, 4]
        state[3] = max(state[3], bstate[b, 3])
    state[0] = base + need[blocks] if made else state[0]
    # deferred proposals in the pass's order (a merge of the blocks' ordered lists)
    out = np.empty(k, np.int64)
    nout = 0
    for b in range(blocks):
        for j in range(deferred_count[b]):
            out[nout] = deferred[count[b] + j]
            nout += 1
    positions = np.sort(out[:nout])
    result = np.empty(nout, np.int64)
    for j in range(nout):
        result[j] = order[positions[j]]
    return R, made, result


# --------------------------------------------------------------------------- driver

def _shuffled_runs(vertex, bits):
    """Sort keys for vertex indices ``vertex`` ((k,) int64): the same runs of ``2**bits``
    consecutive indices in the same order, each run's members in a scrambled order.

    The low bits go through ``x -> (37 x + c) mod 2**bits`` with an offset ``c`` hashed from the
    run: a bijection, so the keys stay distinct and the result deterministic.
    """
    mask = (1 << bits) - 1
    run = vertex >> bits
    low = ((vertex & mask) * 37 + ((run * 2654435761) >> 11)) & mask
    return (run << bits) | low


def auto_hole_edges(m, target_ratio=None, target_count=None):
    """Largest hole (in border edges) that ``close_holes="auto"`` closes for a target.

    A hole whose rim is shorter than a few edges of the result cannot be kept anyway: the
    output's edges are about ``1 / sqrt(ratio)`` times the input's, so a rim of fewer than
    ``AUTO_HOLE_FACTOR / sqrt(ratio)`` input edges spans less than ``AUTO_HOLE_FACTOR`` output
    edges. Kept open, such holes (scanner dropouts) hold their rims until the face budget is
    spent on them and the rest of the surface turns into slivers between them: the 300 k-point
    demo at 1 % scored 648 mm RMS against the theatre with every hole kept, 54 mm with holes of
    up to 16 edges closed. Returns 0 (close nothing) without a face target.
    """
    if target_ratio is not None:
        ratio = float(target_ratio)
    elif target_count is not None and m > 0:
        ratio = int(target_count) / m
    else:
        return 0
    if not ratio < 1.0:
        return 0
    return int(min(AUTO_HOLE_MAX_EDGES, AUTO_HOLE_FACTOR / math.sqrt(max(ratio, 1e-12))))


def _close_inner_holes(positions, triangles, max_edges):
    """:func:`~addon.core.holes.close_small_holes`, keeping the fills of holes only.

    A small patch's outer border is a short loop too, and closing it would glue a back face
    onto the patch. A fill continues the surface around a hole (its normals agree with those of
    the faces at the loop) but faces against the patch on an outer border, so the fills whose
    summed normal points against that of the faces at their loop are dropped again.
    Returns ``(triangles (m', 3) int32, holes closed)``.
    """
    m = len(triangles)
    closed, count = close_small_holes(positions, triangles, max_edges)
    if count == 0:
        return closed, 0
    new = closed[m:]
    loop_of = np.full(len(positions), -1, np.int64)
    for i, loop in enumerate(boundary_loops(triangles, len(positions))):
        loop_of[loop] = i
    n_loops = int(loop_of.max()) + 1

    def area_vectors(tris):
        p = positions[tris]
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])

    fill_loop = loop_of[new[:, 0]]
    fill = np.zeros((n_loops, 3))
    np.add.at(fill, fill_loop, area_vectors(new))
    around = np.zeros((n_loops, 3))
    corner_loop = loop_of[triangles]
    at_loop = np.flatnonzero(corner_loop.max(axis=1) >= 0)
    normals = area_vectors(triangles[at_loop])
    for c in range(3):
        own = corner_loop[at_loop, c] >= 0
        np.add.at(around, corner_loop[at_loop[own], c], normals[own])
    hole = (fill * around).sum(axis=1) > 0.0
    keep = hole[fill_loop]
    return (np.concatenate([closed[:m], new[keep]]).astype(np.int32),
            len(np.unique(fill_loop[keep])))


class Simplifier:
    """Resumable simplification: :meth:`step` does a bounded amount of work, so a caller (the
    Blender operator's timer) can report progress and cancel between steps.

    Parameters are those of :func:`simplify`. The inputs are copied, never modified.
    """

    def __init__(self, positions, triangles, *, target_ratio=None, target_count=None,
                 max_error=None, method="quadric", attributes=None, color_weight=1.0,
                 keep_boundary=True, close_holes="auto", locked=None, seed=0, what="mesh"):
        if method not in METHODS:
            raise ValueError(f"{what}: unknown simplification method {method!r}, "
                             f"expected one of {', '.join(METHODS)}")
        positions = meshutil.check_positions(positions, what)
        n = len(positions)
        if n == 0:
            raise ValueError(f"{what}: the mesh is empty (no vertices)")
        triangles = meshutil.check_triangles(triangles, n, what)
        if len(triangles) == 0:
            raise ValueError(f"{what}: the mesh has no faces to simplify")
        repeated = ((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                    | (triangles[:, 2] == triangles[:, 0]))
        # faces that repeat a vertex carry no surface; they are dropped, not simplified
        self.n_dropped = int(repeated.sum())
        triangles = triangles[~repeated]
        self.n_closed = 0
        if isinstance(close_holes, str):
            if close_holes != "auto":
                raise ValueError(f"{what}: close_holes must be an int or 'auto', got {close_holes!r}")
            max_edges = auto_hole_edges(len(triangles), target_ratio, target_count)
            if max_edges:
                triangles, self.n_closed = _close_inner_holes(positions, triangles, max_edges)
        elif close_holes:
            triangles, self.n_closed = close_small_holes(positions, triangles, int(close_holes))
        m = len(triangles)
        if m == 0:
            raise ValueError(f"{what}: all {self.n_dropped} faces are degenerate "
                             "(each repeats a vertex)")
        if target_ratio is None and target_count is None and max_error is None:
            raise ValueError(f"{what}: give target_ratio, target_count or max_error")
        if target_ratio is not None and target_count is not None:
            raise ValueError(f"{what}: give target_ratio or target_count, not both")
        if target_ratio is not None:
            if not (0.0 <= float(target_ratio) <= 1.0):
                raise ValueError(f"{what}: target_ratio must lie in [0, 1], got {target_ratio}")
            target = int(round(float(target_ratio) * m))
        elif target_count is not None:
            target = int(target_count)
            if target < 0:
                raise ValueError(f"{what}: target_count must be >= 0, got {target}")
            if target > m:
                raise ValueError(f"{what}: target of {target} faces is above the mesh's "
                                 f"{m} faces; nothing to simplify")
        else:
            target = 0
        if max_error is not None and not (float(max_error) >= 0.0):
            raise ValueError(f"{what}: max_error must be >= 0, got {max_error}")
        if locked is not None:
            locked = np.asarray(locked, dtype=bool)
            if locked.shape != (n,):
                raise ValueError(f"{what}: locked must be ({n},) bool, got shape {locked.shape}")

        n_input = n
        self.method = METHODS.index(method)
        self.target = target
        self.m0 = m
        self.original = positions
        lo = positions.min(axis=0)
        scale = float((positions.max(axis=0) - lo).max())
        scale = scale if scale > 0.0 else 1.0
        self.lo, self.scale = lo, scale
        self.P = (positions - lo) / scale
        self.T = triangles.astype(np.int64)
        self.R, self.tstart, self.tcount, used = _build_refs(self.T, n)
        self.bnd, bad, fans, et, ea, eb = _topology(self.T, n, self.R, self.tstart, self.tcount)
        # origin: the input vertex each vertex here stands for (copies of split fans past n)
        self.origin = np.arange(n, dtype=np.int64)
        # quadric only: Melax and random never move a vertex, so a copy that goes along its
        # border would part two hole rims that touched, which they keep apart from the budget
        if fans.any() and self.method == _QUADRIC:
            copies = _split_fans(self.T, n, self.R, self.tstart, self.tcount, fans)
            self.origin = np.concatenate([self.origin, copies])
            n = len(self.origin)
            self.original = self.original[self.origin]
            self.P = self.P[self.origin]
            if locked is not None:
                locked = locked[self.origin]
            self.R, self.tstart, self.tcount, used = _build_refs(self.T, n)
            self.bnd, bad, fans, et, ea, eb = _topology(self.T, n, self.R, self.tstart,
                                                        self.tcount)
        #: vertices added by splitting fans (see ``_split_fans``)
        self.n_split = n - n_input
        self.locked = bad.copy() if locked is None else (bad | locked)
        self.Q = np.zeros((n, 10))
        self.W = np.zeros(n)
        face_quadrics(self.P, self.T, self.Q, self.W)
        self.keep_boundary = bool(keep_boundary)
        if self.keep_boundary and len(et):
            boundary_quadrics(self.P, self.T, et, ea, eb, self.Q, self.W, BOUNDARY_WEIGHT)

        self.C = np.zeros((1, 3))
        self.color_w2 = 0.0
        colors = (attributes or {}).get("colors")
        if colors is not None and self.method == _QUADRIC and color_weight > 0:
            colors = np.asarray(colors)
            if colors.shape[0] != n_input or colors.ndim != 2 or colors.shape[1] < 3:
                raise ValueError(f"{what}: colors must be ({n_input}, 3), got shape {colors.shape}")
            c = colors[self.origin, :3].astype(np.float64)
            self.C = c / 255.0 if colors.dtype == np.uint8 else c
            self.color_w2 = float(color_weight) ** 2
        if self.color_w2 == 0.0:
            self.C = np.zeros((n, 3))

        self.tdead = np.zeros(m, bool)
        self.N0 = _face_normals(self.P, self.T)
        self.vdead = np.zeros(n, bool)
        self.version = np.zeros(n, np.int64)
        self.moved = np.zeros(n, bool)
        self.mark = np.full(n, -1, np.int64)
        self.mark2 = np.full(n, -1, np.int64)
        self.buf = np.empty(n + 1, np.int64)
        self.buf2 = np.empty(n + 1, np.int64)
        self.buf3 = np.empty(n + 1, np.int64)
        self.qbuf = np.zeros(10)
        self.pbuf = np.zeros(3)
        err = _INF if max_error is None else float(max_error) / scale
        self.lim = np.empty(_N_LIMITS)
        self.lim[_L_MIN_COS] = math.cos(math.radians(MAX_FLIP_ANGLE))
        self.lim[_L_MAX_ERR2] = err * err
        self.pass_span = SPAN_WEIGHT if SPAN_IN_PASSES else 0.0
        # [refs fill, heap size, live faces, stamp, collapses, collapses at last build, done,
        #  free pool rows]
        self.state = np.array([used, 0, m, 0, 0, 0, 0, 0], np.int64)
        self.rng = np.random.default_rng(seed)
        self.H, self.E, self.F = _new_heap(16)
        # edge costs run in one block of vertices per thread (the result does not depend on it)
        self.blocks = max(1, min(get_num_threads(), 8))
        self.passes = False
        if self.method == _RANDOM:
            self._new_sweep()
        elif target < m:
            self.switch = max(PASS_SWITCH_FACES, PASS_UNTIL * target)
            self.passes = self.method in (_QUADRIC, _MELAX) and m > self.switch
            if self.passes:
                self.best = np.empty(n)
                self.other = np.empty(n, np.int64)
                self.ccost = np.empty(n)
                self.ca = np.empty(n, np.int64)
                self.cb = np.empty(n, np.int64)
                self.bkeep = np.empty(n, np.int64)
                self.bpos = np.empty((n, 3))
                self.ckeep = np.empty(n, np.int64)
                self.cpos = np.empty((n, 3))
                self.touched = np.zeros(n, np.int64)
                self.low_cost = np.empty((self.blocks, n))
                self.low_from = np.empty((self.blocks, n), np.int64)
                self.pass_id = 0
            else:
                self._start_heap()
        if target >= m:
            self.state[6] = 1

    def _start_heap(self):
        self.passes = False
        self.H, self.E, self.F = _new_heap(3 * self.n_faces // 2 + 16)
        self.H, self.E, self.F = _fill_heap(self.H, self.E, self.F, self.state, self.method,
                                            self.P, self.Q, self.W, self.C, self.color_w2,
                                            self.T, self.tdead, self.vdead, self.version,
                                            self.R, self.tstart, self.tcount, self.locked,
                                            self.bnd, self.keep_boundary, self.blocks)
        self.state[5] = self.state[4]

    def _one_pass(self):
        """One pass of proposals (see ``_pass_candidates``); hands over to the heap once the
        mesh is small enough or a pass gets nowhere."""
        s = self
        # collapses still wanted (an interior collapse removes two faces), leaving the last
        # part to the heap
        goal = int(math.ceil((s.n_faces - s.switch) / 2.0))
        if goal < PASS_MIN_SHARE * s.n_faces / 2.0:
            # a pass costs as much as proposing for the whole mesh (about one vertex per two
            # faces): for only a few more collapses the heap is cheaper
            s.best = s.other = s.ccost = s.ca = s.cb = s.touched = s.low_cost = s.low_from = None
            s.bkeep = s.bpos = s.ckeep = s.cpos = None
            s._start_heap()
            return
        count = _pass_candidates(s.method, s.P, s.Q, s.W, s.C, s.color_w2, s.T, s.tdead,
                                 s.vdead, s.R, s.tstart, s.tcount, s.locked, s.bnd,
                                 s.keep_boundary, s.best, s.other, s.bkeep, s.bpos,
                                 s.low_cost, s.low_from, s.ccost, s.ca, s.cb, s.ckeep, s.cpos)
        made = 0
        if count and goal > 0:
            costs = s.ccost[:count]
            order = np.argsort(costs, kind="stable")
            at = min(goal, max(1, int(count * PASS_SHARE))) - 1
            error_goal = PASS_ERROR_FACTOR * costs[order[at]]
            steps = PASS_STEPS_PER_OCTAVE if s.pass_id == 0 else PASS_STEPS_LATER
            if steps:
                sel = np.flatnonzero(costs <= error_goal)
                step = np.floor(np.log2(np.maximum(costs[sel], 1e-300)) * steps)
                step = (step - step.min()).astype(np.int64) if len(sel) else step.astype(np.int64)
                vertex = s.ca[sel]
                if s.pass_id == 0 and PASS_SHUFFLE_BITS:
                    vertex = _shuffled_runs(vertex, PASS_SHUFFLE_BITS)
                order = sel[np.argsort(step * len(s.P) + vertex, kind="stable")]
            s.pass_id += 1
            s.R, made, order = _pass_apply_blocks(order, costs, s.ca[:count], s.cb[:count],
                                                  s.ckeep[:count], s.cpos[:count], error_goal,
                                                  goal, s.P, s.Q, s.W, s.T, s.N0, s.tdead,
                                                  s.vdead, s.version, s.moved, s.R, s.tstart,
                                                  s.tcount, s.bnd, s.state, s.mark, s.mark2,
                                                  s.touched, s.pass_id, s.lim,
                                                  s.pass_span, PASS_BLOCKS)
            s.R, late = _pass_apply(order, costs, s.ca[:count], s.cb[:count], s.ckeep[:count],
                                    s.cpos[:count], error_goal, goal - made,
                                    s.target, s.method, s.P, s.Q, s.W, s.C, s.color_w2, s.T,
                                    s.N0, s.tdead, s.vdead, s.version, s.moved, s.R, s.tstart,
                                    s.tcount, s.locked, s.bnd, s.keep_boundary, s.state, s.mark,
                                    s.mark2, s.touched, s.pass_id, s.buf, s.buf2, s.qbuf,
                                    s.pbuf, s.lim, s.pass_span)
            made += late
        if s.n_faces <= s.target:
            s.state[6] = 1
        elif made == 0 or s.n_faces <= s.switch:
            s.best = s.other = s.ccost = s.ca = s.cb = s.touched = s.low_cost = s.low_from = None
            s.bkeep = s.bpos = s.ckeep = s.cpos = None
            s._start_heap()

    def _new_sweep(self):
        self.order = self.rng.permutation(len(self.P)).astype(np.int64)
        self.picks = self.rng.random(len(self.P))
        self.pos = 0
        self.sweep_start = int(self.state[4])

    @property
    def done(self) -> bool:
        return bool(self.state[6])

    @property
    def n_faces(self) -> int:
        """Faces left now."""
        return int(self.state[2])

    @property
    def fraction(self) -> float:
        """Share of the work done, 0..1 (faces removed over faces to remove)."""
        if self.done:
            return 1.0
        todo = self.m0 - self.target
        return 0.0 if todo <= 0 else min(1.0, (self.m0 - self.n_faces) / todo)

    def step(self, budget: int = 200_000) -> bool:
        """Run up to ``budget`` candidate collapses; returns True once finished."""
        if self.done:
            return True
        s = self
        if s.passes:
            s._one_pass()
        elif s.method == _RANDOM:
            s.R, s.pos = _random_steps(s.order, s.picks, s.pos, budget, s.target, s.P, s.Q, s.W,
                                       s.T, s.N0, s.tdead, s.vdead, s.version, s.moved, s.R, s.tstart,
                                       s.tcount, s.locked, s.bnd, s.keep_boundary, s.state,
                                       s.mark, s.mark2, s.buf, s.buf2, s.buf3, s.qbuf,
                                       s.lim)
            if not s.done and s.pos >= len(s.order):
                if s.state[4] == s.sweep_start:
                    s.state[6] = 1  # a whole sweep without a collapse: stuck
                else:
                    s._new_sweep()
        else:
            s.R, s.H, s.E, s.F = _heap_steps(budget, s.target, s.method, s.P, s.Q, s.W, s.C,
                                             s.color_w2, s.T, s.N0, s.tdead, s.vdead, s.version,
                                             s.moved, s.R, s.tstart, s.tcount, s.locked, s.bnd,
                                             s.keep_boundary, s.H, s.E, s.F, s.state, s.mark,
                                             s.mark2, s.buf, s.buf2, s.buf3, s.qbuf, s.pbuf,
                                             s.lim, s.blocks,
                                             math.cos(math.radians(TURN_ANGLE)), TURN_PENALTY,
                                             SPAN_WEIGHT)
        return self.done

    def result(self):
        """The current mesh: ``(positions (n', 3) float64, triangles (m', 3) int32,
        birth_vertex (n',) int32)``; unmoved vertices keep their exact input coordinates."""
        tris = self.T[~self.tdead]
        used = np.unique(tris.ravel())
        P = self.P[used]
        origin = self.origin[used]
        # copies of a split fan that still coincide (within rounding: a corner is placed at the
        # solution of its quadric) are one vertex again: ``key`` is the first such copy
        key = np.arange(len(used))
        if self.n_split:
            order = np.argsort(origin, kind="stable")
            first = np.r_[0, np.flatnonzero(np.diff(origin[order])) + 1]
            head = np.repeat(order[first], np.diff(np.r_[first, len(order)]))
            near = (np.abs(P[order] - P[head]).max(axis=1) <= 1e-12)
            key[order[near]] = head[near]
        reps, inverse = np.unique(key, return_inverse=True)
        used, P = used[reps], P[reps]
        out = self.original[used].copy()
        moved = self.moved[used]
        out[moved] = P[moved] * self.scale + self.lo
        remap = np.empty(len(self.origin), np.int64)
        remap[np.unique(tris.ravel())] = inverse.ravel()
        return out, remap[tris].astype(np.int32), self.origin[used].astype(np.int32)


def simplify(positions, triangles, *, target_ratio=None, target_count=None, max_error=None,
             method="quadric", attributes=None, color_weight=1.0, keep_boundary=True,
             close_holes="auto", locked=None, seed=0, progress=None, what="mesh"):
    """Simplify a triangle mesh by edge collapse.

    Parameters
    ----------
    positions : (n, 3) float64
        Vertex coordinates. Not modified.
    triangles : (m, 3) int
        Vertex indices, counter-clockwise. Faces repeating a vertex are dropped first.
    target_ratio : float in [0, 1], optional
        Stop once at most ``round(target_ratio * m)`` faces are left.
    target_count : int, optional
        Stop once at most this many faces are left; above ``m`` is an error.
    max_error : float, optional
        Never make a collapse whose quadric error (area-weighted RMS distance of the new vertex
        to the planes of the input faces merged into it, in the units of ``positions``) exceeds
        this. Alone (no target) it simplifies as far as the error allows.
    method : {"quadric", "melax", "random"}
    attributes : dict, optional
        Per-vertex arrays the cost may weigh; ``"colors"`` (n, 3) uint8 (or float in 0..1)
        makes quadric collapses across colour changes expensive.
    color_weight : float
        Weight of a full colour difference, in units of the bounding box size.
    keep_boundary : bool
        Keep open borders in place (holes neither grow nor close).
    close_holes : int or "auto"
        First close every hole of at most this many border edges
        (:func:`addon.core.holes.close_small_holes`; scanner dropouts), 0 keeps every hole.
        ``"auto"`` (the default) closes the holes too small to survive the target, those whose
        rim has fewer than ``3 / sqrt(ratio)`` edges (:func:`auto_hole_edges`: 9 at 10 %, 30 at
        1 %), and none when there is only ``max_error``. The closing faces only join existing
        vertices, so ``birth_vertex`` is unaffected.
    locked : (n,) bool, optional
        Vertices that must neither move nor disappear.
    seed : int
        Seed of the random method (the others are deterministic anyway).
    progress : callable(fraction: float) -> bool, optional
        Called between chunks of work; returning True cancels with :class:`SimplifyCancelled`.
    what : str
        Name used in error messages.

    Returns
    -------
    positions : (n', 3) float64
    triangles : (m', 3) int32
        Counter-clockwise as the input; ``m' > target`` only when no further collapse is valid.
    birth_vertex : (n',) int32
        Input vertex each output vertex continues; vertices no face uses are dropped.

    Raises
    ------
    ValueError
        Empty mesh, bad shapes or indices, a target above the face count, bad parameters.
    SimplifyCancelled
        When ``progress`` returned True.
    """
    s = Simplifier(positions, triangles, target_ratio=target_ratio, target_count=target_count,
                   max_error=max_error, method=method, attributes=attributes,
                   color_weight=color_weight, keep_boundary=keep_boundary,
                   close_holes=close_holes, locked=locked, seed=seed, what=what)
    budget = max(50_000, s.m0 // 20)
    while not s.step(budget):
        if progress is not None and progress(s.fraction):
            raise SimplifyCancelled(f"{what}: simplification cancelled")
    if progress is not None:
        progress(1.0)
    return s.result()
