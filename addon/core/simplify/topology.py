"""Mesh topology on flat arrays: vertex -> face lists, boundary and non-manifold vertices, the
split of touching fans, and the small ring/shared-face helpers every other kernel uses.

``T`` (m, 3) int32 triangles; the vertex -> faces lists are CSR rows ``R[tstart[v]:tstart[v] +
tcount[v]]`` (int32 face ids, int64 ``tstart`` and ``tcount``), with dead faces (``tdead``)
skipped by the readers.
"""

from __future__ import annotations

import numpy as np

from ..quadric import borrow, njit, triangle_normal


@njit(cache=True, error_model="numpy")
def _borrowed(geom, flags, refs):
    """The ``geom``, ``flags`` and ``refs`` bundles (see :mod:`.options`) with every array
    borrowed (:func:`addon.core.quadric.borrow`): what every kernel hands its helpers. A kernel
    that reallocates ``R`` keeps its own reference to the real one."""
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    return ((borrow(P), borrow(Q), borrow(W), borrow(C), borrow(T), borrow(N0)),
            (borrow(tdead), borrow(vdead), borrow(version), borrow(moved), borrow(bnd),
             borrow(locked)),
            (borrow(R), borrow(tstart), borrow(tcount)))


@njit(cache=True, error_model="numpy")
def _opened(opts, geom, flags, refs):
    """Every array of the ``opts``, ``geom``, ``flags`` and ``refs`` bundles, borrowed (see
    :func:`_borrowed`), in one flat tuple: ``(method, keep_boundary, params, P, Q, W, C, T,
    N0, tdead, vdead, version, moved, bnd, locked, R, tstart, tcount)``, what a kernel that
    only reads them (no reallocated ``R``) opens at entry."""
    method, keep_boundary, params = opts
    geom, flags, refs = _borrowed(geom, flags, refs)
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    return (method, keep_boundary, borrow(params), P, Q, W, C, T, N0, tdead, vdead, version,
            moved, bnd, locked, R, tstart, tcount)


@njit(cache=True, error_model="numpy")
def _borrowed_scratch(scratch):
    """The ``scratch`` bundle with every array borrowed (see :func:`_borrowed`)."""
    mark, mark2, buf, buf2, buf3, qbuf, pbuf = scratch
    return (borrow(mark), borrow(mark2), borrow(buf), borrow(buf2), borrow(buf3), borrow(qbuf),
            borrow(pbuf))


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
    R = np.empty(max(2 * acc, 16), np.int32)
    fill = tstart.copy()
    for t in range(m):
        for c in range(3):
            v = T[t, c]
            R[fill[v]] = t
            fill[v] += 1
    return R, tstart, tcount, acc


@njit(cache=True, error_model="numpy")
def _face_normals(P, T):
    """Unnormalised face normals (twice the area vector), (m, 3) float32: the flip check only
    reads their direction (12 bytes a face less than float64)."""
    N = np.empty((T.shape[0], 3), np.float32)
    for t in range(T.shape[0]):
        N[t, 0], N[t, 1], N[t, 2] = triangle_normal(P, T, t)
    return N


@njit(cache=True, error_model="numpy", inline="always")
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
    ``T`` (m, 3) int32 is rewritten in place (the corners of the later fans get the new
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
def _ring_shared(v, T, tdead, R, tstart, tcount, buf, cnt):
    """:func:`_ring` without a stamp array, and with the number of live faces of ``v`` that
    hold each neighbour: ``buf[:k]`` the same neighbours in the same order (first seen first),
    deduplicated against those found so far, and ``cnt[i] == _shared(v, buf[i], ...)``.
    A ring has about six members, so the scan is as cheap as the stamps, and a block of
    vertices costed in a thread of its own needs no (n,) stamp and ring arrays. Costing an edge
    needs its face count (border, interior or non-manifold); counted here, from the faces the
    ring reads anyway, it saves a second walk over ``v``'s faces per edge (``_shared``).
    ``buf`` and ``cnt`` need ``2 * tcount[v]`` rows; returns ``k``."""
    k = 0
    for i in range(tstart[v], tstart[v] + tcount[v]):
        t = R[i]
        if tdead[t]:
            continue
        for c in range(3):
            w = T[t, c]
            if w == v:
                continue
            seen = False
            for j in range(k):
                if buf[j] == w:
                    cnt[j] += 1
                    seen = True
                    break
            if not seen:
                buf[k] = w
                cnt[k] = 1
                k += 1
    return k


@njit(cache=True, error_model="numpy")
def _ring_buffer(tcount, lo, hi):
    """A buffer for :func:`_ring_shared` of any vertex in ``[lo, hi)``: (2 max tcount + 1,)."""
    most = 0
    for v in range(lo, hi):
        if tcount[v] > most:
            most = tcount[v]
    return np.empty(2 * most + 1, np.int64)


@njit(cache=True, error_model="numpy", inline="always")
def _shared(a, b, T, tdead, R, tstart, tcount):
    """Number of live faces holding both ``a`` and ``b`` (0: no edge, 1: border, 2: inside).

    This, :func:`_has` and :func:`_normal` are inlined into their callers (numba's
    ``inline="always"``): tiny, called millions of times, and compiled apart they took two or
    three signatures each (int32 and int64 vertex ids, literal constants)."""
    s = np.int64(0)  # typed: a literal 0 gave the callers' callees a literal signature too
    for i in range(tstart[a], tstart[a] + tcount[a]):
        t = R[i]
        if not tdead[t] and _has(T, t, b):
            s += 1
    return s


@njit(cache=True, error_model="numpy", inline="always")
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
