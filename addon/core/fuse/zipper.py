"""Zippering the borders between stations' pieces (Turk and Levoy 1994), on flat arrays.

After the redundant triangles of overlapping stations are dropped (one-sided borders: only one
station's triangles reach across an owner border), the fused mesh is a patchwork of station
pieces with a slit about one sample wide between them. Hole closing cannot reach a slit: its two
rims belong to different meshes, so they are no single border loop. :func:`zipper_borders`
stitches each pair of facing border chains of different stations with a strip of triangles:

1. Border half-edges ``a -> b`` (whose face lies on their left seen from the normal) are chained
   into loops, or open chains where several border edges meet at a vertex; each border vertex gets its face normal and
   the *open side* (``(b - a) x n``, away from its faces).
2. Each border vertex is matched to the nearest border vertex of another station within
   ``factor`` times its local edge length, on its open side, with a normal within 60 degrees
   and (symmetrically) itself on the open side of that vertex.
3. Walking a loop, consecutive vertices matched into one other loop, whose matches step
   backwards along that loop (facing chains run in opposite directions), form a chain pair.
4. Each strip between the chains is triangulated by the shortest-diagonal merge walk
   (Christiansen and Sederberg 1978; Fuchs, Kedem and Uselton 1977): at each step the next
   triangle takes the next edge of the chain whose diagonal is shorter. Each triangle reuses a
   border half-edge in reverse, so it is oriented like its neighbours.

A triangle is left out when an edge is longer than the tolerance, when its centre lies off a
corner's fitted plane by more than ``flat`` of its longest edge plus twice the corner's position
error (a strip across a crease, where a wall's border meets the floor's, or across a depth
step), when its normal turns away from a corner's faces by more than the match angle, when its
border half-edge was used by an earlier strip, or when one of its new directed edges exists
already (so no edge gets a third face, no face is made twice and each chain pair is stitched
once). Last, a new triangle with another layer of the mesh close
along its normal at its centre (a strip over a stretch where the rims overlap) is dropped, and so
are the new triangles that would pinch a vertex (meet its old faces at the vertex alone, a second
fan there: see :func:`_drop_new_pinches`). Small holes left over are the dropout closer's.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.typed import Dict

from ..quadric import corner_normal

#: match reach in local edge lengths (the slit of one-sided borders is about one sample wide)
ZIPPER_FACTOR = 2.0
#: largest angle between the normals of matched border vertices
ZIPPER_NORMAL_DEG = 60.0
#: a match lies this share of the reach in front of the other's rim (on its open side)
ZIPPER_FRONT = 0.1
#: a new triangle's centre lies within this share of its longest edge (plus twice the corner's
#: position error) of each corner's plane
ZIPPER_FLAT = 0.05
#: new triangles over another layer within this many local edge lengths are dropped
ZIPPER_LAYER_CHECK = 0.5
#: at most this many steps back along the other loop between two neighbours' matches
MAX_MATCH_STEP = 4
#: a one-sided border's dropped triangle is kept when no kept triangle lies within this many of
#: its longest edges along its normal (see :func:`uncovered_triangles`)
GAP_REACH = 1.0


def _vertex_frames(positions, triangles, tails, heads):
    """Local edge length (n,), normals and open-side directions ((n, 3) each) of the border
    vertices (zero elsewhere)."""
    n = len(positions)
    t = triangles.astype(np.int64)
    # only border vertices are asked for (the others get zeros): their sums need only the faces
    # touching them, in the same order (4 M demo: 13 s over all 6.2 M faces)
    on = np.zeros(n, np.bool_)
    on[tails] = True
    on[heads] = True
    t = t[on[t].any(axis=1)]
    a, b, c = (positions[t[:, k]] for k in range(3))
    face_n = np.cross(b - a, c - a)
    # bincount, not np.add.at (the same sums in the same order; 4 M demo: 23 s of np.add.at)
    normals = np.zeros((n, 3))
    for k in range(3):
        for d in range(3):
            normals[:, d] += np.bincount(t[:, k], face_n[:, d], minlength=n)
    lens = np.linalg.norm(normals, axis=1)
    normals /= np.maximum(lens, 1e-300)[:, None]
    # local edge length: mean of each vertex's face edges
    ea = t.ravel()
    eb = np.roll(t, -1, axis=1).ravel()
    length = np.linalg.norm(positions[ea] - positions[eb], axis=1)
    total = np.bincount(ea, length, minlength=n) + np.bincount(eb, length, minlength=n)
    count = np.bincount(ea, minlength=n) + np.bincount(eb, minlength=n)
    local = total / np.maximum(count, 1)
    # open side: each border half-edge a -> b has its face on the left seen from the normal,
    # so (b - a) x n points away from it; a vertex takes the sum of its two border edges'
    d = positions[heads] - positions[tails]
    out = np.cross(d, normals[tails])
    opens = np.zeros((n, 3))
    into = np.cross(d, normals[heads])
    for k in range(3):
        opens[:, k] = np.bincount(tails, out[:, k], minlength=n) + np.bincount(heads, into[:, k], minlength=n)
    opens /= np.maximum(np.linalg.norm(opens, axis=1), 1e-300)[:, None]
    return local, normals, opens


def _border_chains(tails, heads, n):
    """Border half-edges chained into closed loops and, where a vertex has several border edges
    (two holes or pieces touching at a corner), open chains ending at it.

    Returns
    -------
    chain_vertices : (s,) int64, each chain's vertices in border order, chain after chain (a
        closed loop lists each vertex once, an open chain its last head too)
    chain_start : (c + 1,) int64
    closed : (c,) bool
    """
    n_out = np.bincount(tails, minlength=n)
    n_in = np.bincount(heads, minlength=n)
    good = (n_out == 1) & (n_in == 1)
    out_edge = np.full(n, -1, np.int64)
    single = n_out[tails] == 1
    out_edge[tails[single]] = np.flatnonzero(single)
    succ = np.where(good[heads], out_edge[heads], -1)
    has_pred = good[tails]
    succ_list = succ.tolist()
    tails_list, heads_list = tails.tolist(), heads.tolist()
    seen = [False] * len(succ_list)
    verts, starts, closed = [], [0], []
    # open chains first: from every edge whose tail is a meeting vertex (or has no inflow)
    for start in np.flatnonzero(~has_pred).tolist():
        e = start
        while e >= 0 and not seen[e]:
            seen[e] = True
            verts.append(tails_list[e])
            last = e
            e = succ_list[e]
        verts.append(heads_list[last])
        starts.append(len(verts))
        closed.append(False)
    for start in range(len(succ_list)):
        if seen[start]:
            continue
        e = start
        while e >= 0 and not seen[e]:
            seen[e] = True
            verts.append(tails_list[e])
            e = succ_list[e]
        starts.append(len(verts))
        closed.append(e == start)
    return (np.asarray(verts, np.int64), np.asarray(starts, np.int64), np.asarray(closed, np.bool_))


@njit(cache=True)
def _match_kernel(queries, q_label, q_tol, q_normal, q_open, points, p_label, p_normal, p_open,
                  cell_start, cell_items, lo, cell, dims, reach, cos_normal, front):
    """Nearest point of another label within q_tol on the open side of each query, -1 if none.

    ``points`` are the same border vertices as ``queries`` (the grid's items are their rows).
    """
    n_q = len(queries)
    out = np.full(n_q, -1, np.int64)
    for q in range(n_q):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        tol = q_tol[q]
        best = tol * tol
        cx = int(np.floor((x - lo[0]) / cell))
        cy = int(np.floor((y - lo[1]) / cell))
        cz = int(np.floor((z - lo[2]) / cell))
        for ix in range(max(cx - reach, 0), min(cx + reach, dims[0] - 1) + 1):
            for iy in range(max(cy - reach, 0), min(cy + reach, dims[1] - 1) + 1):
                base = (ix * dims[1] + iy) * dims[2]
                for iz in range(max(cz - reach, 0), min(cz + reach, dims[2] - 1) + 1):
                    c = base + iz
                    for s in range(cell_start[c], cell_start[c + 1]):
                        p = cell_items[s]
                        if p_label[p] == q_label[q]:
                            continue
                        dx = points[p, 0] - x
                        dy = points[p, 1] - y
                        dz = points[p, 2] - z
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 > best:
                            continue
                        if (q_normal[q, 0] * p_normal[p, 0] + q_normal[q, 1] * p_normal[p, 1]
                                + q_normal[q, 2] * p_normal[p, 2]) < cos_normal:
                            continue
                        # each on the other's open side, by a little more than nothing: rims
                        # that overlap (a double layer, not a slit) would fold a strip over
                        # one piece (bunny: front 0.1 of the reach, 0.25 behind allowed
                        # instead: double layers 0.95 -> 1.14 %)
                        lim = front * tol
                        if dx * q_open[q, 0] + dy * q_open[q, 1] + dz * q_open[q, 2] < lim:
                            continue
                        if -(dx * p_open[p, 0] + dy * p_open[p, 1] + dz * p_open[p, 2]) < lim:
                            continue
                        best = d2
                        out[q] = p
    return out


@njit(cache=True)
def _d2(positions, u, v):
    dx = positions[u, 0] - positions[v, 0]
    dy = positions[u, 1] - positions[v, 1]
    dz = positions[u, 2] - positions[v, 2]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def _try_triangle(positions, normals, planes, error, tol, cos_normal, flat, new_edges, n, u, v, w, out,
                  n_out):
    """Append (u, v, w) to out when it passes the checks; returns the new count. One of its
    edges is a border half-edge reversed: its key in ``new_edges`` marks that border edge used."""
    t = max(tol[u], tol[v], tol[w])
    t2 = t * t
    duv, dvw, dwu = _d2(positions, u, v), _d2(positions, v, w), _d2(positions, w, u)
    if duv > t2 or dvw > t2 or dwu > t2:
        return n_out
    # its centre on each corner's plane, within flat x its longest edge and the corner's error:
    # a strip across a crease (a wall's border meeting the floor's) or a step lies off one (300 k
    # demo: the strips' triangles 8.0 mm area-weighted RMS off the theatre without this check,
    # 6.4 with it, as the station triangles)
    lim = flat * np.sqrt(max(duv, dvw, dwu))
    for x in (u, v, w):
        off = 0.0
        for d in range(3):
            centre = (positions[u, d] + positions[v, d] + positions[w, d]) / 3.0
            off += (centre - positions[x, d]) * planes[x, d]
        if abs(off) > lim + 2.0 * error[x]:
            return n_out
    nx, ny, nz = corner_normal(positions, u, v, w)
    # facing like each corner's faces (within the match angle): a triangle folded over a
    # piece's rim, or across a crease, turns away from one of them
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if not length > 0.0:
        return n_out
    corners = (u, v, w)
    for k in range(3):
        x = corners[k]
        if nx * normals[x, 0] + ny * normals[x, 1] + nz * normals[x, 2] < cos_normal * length:
            return n_out
    # directed edges u -> v, v -> w, w -> u: the cross-station ones are new (station meshes
    # share no vertex), the third reverses a border half-edge (no face runs that way yet);
    # none may have been made by an earlier new triangle
    keys = np.empty(3, np.int64)
    for k in range(3):
        a = corners[k]
        b = corners[(k + 1) % 3]
        keys[k] = a * n + b
    for k in range(3):
        if keys[k] in new_edges:
            return n_out
    for k in range(3):
        new_edges[keys[k]] = 1
    out[n_out, 0] = u
    out[n_out, 1] = v
    out[n_out, 2] = w
    return n_out + 1


@njit(cache=True)
def _zip_kernel(positions, normals, planes, error, tol, cos_normal, flat, loop_vertices, loop_start,
                closed, loop_of, pos_in_loop, match, max_step, n):
    """Stitch every chain pair; returns (k, 3) int64 new triangles."""
    n_b = len(loop_vertices)
    new_edges = Dict.empty(key_type=types.int64, value_type=types.int64)
    out = np.empty((2 * n_b + 3, 3), np.int64)
    n_out = 0
    n_loops = len(loop_start) - 1
    a_chain = np.empty(n_b + 1, np.int64)
    c_chain = np.empty(n_b + 1, np.int64)
    for L in range(n_loops):
        s0 = loop_start[L]
        size = loop_start[L + 1] - s0
        if size < 2:
            continue
        # a vertex "links" to its successor when both match into one other loop and the
        # successor's match is at most max_step back along it
        link = np.zeros(size, np.bool_)
        for i in range(size if closed[L] else size - 1):
            v = loop_vertices[s0 + i]
            w = loop_vertices[s0 + (i + 1) % size]
            mv, mw = match[v], match[w]
            if mv < 0 or mw < 0:
                continue
            M = loop_of[mv]
            if M < 0 or loop_of[mw] != M or M == L:
                continue
            m_size = loop_start[M + 1] - loop_start[M]
            step = pos_in_loop[mv] - pos_in_loop[mw]
            if closed[M]:
                step = step % m_size
            if 0 <= step <= max_step:
                link[i] = True
        # start after a break so runs do not wrap; a loop linked all round is cut at 0
        first = 0
        if closed[L]:
            for i in range(size):
                if not link[i]:
                    first = (i + 1) % size
                    break
        i = 0
        while i < size:
            if not link[(first + i) % size]:
                i += 1
                continue
            # a run of links from vertex first + i
            k = 0
            a_chain[0] = loop_vertices[s0 + (first + i) % size]
            while i < size and link[(first + i) % size]:
                k += 1
                a_chain[k] = loop_vertices[s0 + (first + i + 1) % size]
                i += 1
            # the other chain: backwards along M from the match of the first to that of the last
            M = loop_of[match[a_chain[0]]]
            m0 = loop_start[M]
            m_size = loop_start[M + 1] - m0
            p_first = pos_in_loop[match[a_chain[0]]]
            p_last = pos_in_loop[match[a_chain[k]]]
            l = p_first - p_last
            if closed[M]:
                l = l % m_size
            if l < 0 or l > max_step * k or (closed[M] and l >= m_size - 1):
                continue
            for j in range(l + 1):
                c_chain[j] = loop_vertices[m0 + (p_first - j) % m_size]
            # merge walk: advance the chain whose new diagonal is shorter
            ia = 0
            jc = 0
            while ia < k or jc < l:
                if ia == k:
                    go_a = False
                elif jc == l:
                    go_a = True
                else:
                    go_a = _d2(positions, a_chain[ia + 1], c_chain[jc]) <= _d2(positions, a_chain[ia], c_chain[jc + 1])
                if go_a:
                    # reuses a_i -> a_{i+1} in reverse
                    n_out = _try_triangle(positions, normals, planes, error, tol, cos_normal, flat,
                                          new_edges, n, a_chain[ia], c_chain[jc], a_chain[ia + 1],
                                          out, n_out)
                    ia += 1
                else:
                    # reuses the other mesh's border half-edge c_{j+1} -> c_j in reverse
                    n_out = _try_triangle(positions, normals, planes, error, tol, cos_normal, flat,
                                          new_edges, n, c_chain[jc], c_chain[jc + 1], a_chain[ia],
                                          out, n_out)
                    jc += 1
    return out[:n_out]


def zipper_borders(positions, triangles, labels, *, factor: float = ZIPPER_FACTOR,
                   normal_deg: float = ZIPPER_NORMAL_DEG, front: float = ZIPPER_FRONT,
                   layer_check: float = ZIPPER_LAYER_CHECK, flat: float = ZIPPER_FLAT,
                   plane_normals=None, plane_error=None):
    """Stitch the facing borders of different stations' pieces (see the module docstring).

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
        Counter-clockwise seen from the normal; each triangle's corners share one label.
    labels : (n,) int
        Station (piece) of each vertex; only borders of different labels are stitched.
    factor : float
        Match reach and longest new edge, in local edge lengths (mean of a vertex's edges).
    normal_deg : float
        Largest angle between the vertex normals of two matched border vertices.
    front : float
        How far (in reaches) a match must lie in front of the other's rim, on its open side.
    layer_check : float
        Drop the new triangles with another layer of the mesh within this many local edge
        lengths along their normal at their centre (0: no check).
    flat : float
        Drop the new triangles whose centre lies off a corner's plane by more than this share
        of their longest edge plus twice the corner's ``plane_error``.
    plane_normals : (n, 3) float, optional
        Unit normals of the vertices' fitted planes (zero rows: none); the vertex normal of
        the mesh where missing or not given.
    plane_error : (n,) float, optional
        Position error of each vertex along its plane's normal (default 0).

    Returns
    -------
    triangles : (m + k, 3) int32
        The input triangles followed by the k stitching triangles.
    n_new : int
        k.
    """
    from ..holes import _border_halfedges
    from ..spatial_grid import build_point_index

    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles).reshape(-1, 3)
    labels = np.asarray(labels).reshape(-1)
    n = len(positions)
    if len(labels) != n:
        raise ValueError(f"zipper: {len(labels)} labels for {n} vertices")
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= n):
        raise ValueError("zipper: triangle corners out of range")
    plain = np.ascontiguousarray(triangles, dtype=np.int32)
    if len(triangles) == 0 or len(np.unique(labels)) < 2:
        return plain, 0
    tails, heads, _ = _border_halfedges(plain, n)
    # an edge two faces use in the same direction (a flipped triangle of a station mesh; the
    # bunny's have 822) is listed twice and is no border: a third face there would make it
    # non-manifold
    key = np.minimum(tails, heads) * n + np.maximum(tails, heads)
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    single = first[counts == 1]
    tails, heads = tails[single], heads[single]
    if len(tails) == 0:
        return plain, 0
    loop_vertices, loop_start, closed = _border_chains(tails, heads, n)
    sizes = np.diff(loop_start)
    local, normals, opens = _vertex_frames(positions, plain, tails, heads)
    tol = factor * local
    # chain and place of each border vertex; a vertex where chains meet has neither (it is
    # matched from, never to: its place along the other chain is not one)
    owner = np.repeat(np.arange(len(sizes)), sizes)
    place = np.arange(len(loop_vertices)) - np.repeat(loop_start[:-1], sizes)
    n_uses = np.bincount(loop_vertices, minlength=n)
    once = n_uses[loop_vertices] == 1
    loop_of = np.full(n, -1, np.int64)
    loop_of[loop_vertices[once]] = owner[once]
    pos_in_loop = np.full(n, -1, np.int64)
    pos_in_loop[loop_vertices[once]] = place[once]
    border = np.unique(loop_vertices)
    cos_normal = float(np.cos(np.radians(normal_deg)))
    bp = positions[border]
    btol = tol[border]
    radius = max(float(btol.max()), 1e-12)
    index = build_point_index(bp, radius)
    g = index.grid
    reach = int(np.ceil(radius / g.cell))
    found = _match_kernel(bp, labels[border].astype(np.int64), btol, normals[border], opens[border],
                          bp, labels[border].astype(np.int64), normals[border], opens[border],
                          g.cell_start, g.cell_items.astype(np.int64), g.lo, float(g.cell),
                          g.dims.astype(np.int64), reach, cos_normal,
                          float(front))
    match = np.full(n, -1, np.int64)
    match[border] = np.where(found >= 0, border[np.maximum(found, 0)], -1)
    if plane_normals is None:
        planes = normals
    else:
        planes = np.asarray(plane_normals, np.float64).reshape(n, 3)
        # a vertex without a fitted plane takes its faces' normal
        none = ~(np.abs(planes).sum(axis=1) > 0)
        planes = np.where(none[:, None], normals, planes)
    planes = np.ascontiguousarray(planes)
    error = (np.zeros(n) if plane_error is None
             else np.ascontiguousarray(plane_error, dtype=np.float64).reshape(n))
    new = _zip_kernel(positions, normals, planes, error, tol, cos_normal, float(flat), loop_vertices,
                      loop_start, closed, loop_of, pos_in_loop, match, MAX_MATCH_STEP, n)
    if len(new) == 0:
        return plain, 0
    out = np.concatenate([plain, new.astype(np.int32)])
    if layer_check > 0:
        # a strip over a stretch where the rims overlap lies on top of a piece (the demo: 0.30
        # -> 0.61 % double layers without this check): drop the new triangles whose centre has
        # another layer within layer_check local edge lengths along its normal
        over = _over_a_layer(positions, out, len(plain), layer_check * local)
        new = new[~over]
        out = np.concatenate([plain, new.astype(np.int32)])
    out = _drop_new_pinches(plain, out, n)
    return out, int(len(out) - len(plain))


def _pinched(triangles, n):
    """(n,) bool: vertices whose faces are not one fan (a disk, or one fan with two border
    edges), or that lie on an edge with more than two faces; the simplifier's test
    (:func:`addon.core.simplify.topology._topology`)."""
    t = np.asarray(triangles, np.int64)
    e = np.sort(np.stack([t, np.roll(t, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    key, count = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    a, b = key // n, key % n
    n_edges = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    border = count == 1
    n_border = np.bincount(a[border], minlength=n) + np.bincount(b[border], minlength=n)
    n_faces = np.bincount(t.ravel(), minlength=n)
    fan = ((n_border == 0) & (n_edges == n_faces)) | ((n_border == 2) & (n_edges == n_faces + 1))
    bad = (n_faces > 0) & ~fan
    many = count > 2
    bad[a[many]] = True
    bad[b[many]] = True
    return bad


def _drop_new_pinches(plain, out, n):
    """Leave out the new triangles (rows ``len(plain):`` of ``out``) that make a vertex a pinch
    (several fans touching at one point, see :func:`_pinched`) where it was one fan before.

    The simplifier gives each fan of a pinched vertex a vertex of its own and simplifies them
    apart; the tiled job then merges the copies again by the scan point they continue, so two
    fans that each gained a face on one edge leave it with three (the 300 k demo in 8 m tiles
    at 10 %: 4-5 non-manifold edges, all at zipper pinches). New triangles only join fans, so
    at such a vertex the old faces are one fan still: the new triangles of its other fans (those
    meeting the old ones at the vertex alone) go. Dropping them can pinch another vertex, so
    this repeats until none is left. Pinches the station meshes had already stay.
    """
    m = len(plain)
    new = np.asarray(out[m:], np.int64)
    keep = np.ones(len(new), np.bool_)
    # a vertex's pinch depends on its own faces only: only the new triangles' corners can
    # change, so only the old faces at them are looked at (4 M demo: 32 s over the whole mesh)
    touched = np.zeros(n, np.bool_)
    touched[new.ravel()] = True
    near = np.flatnonzero(touched[np.asarray(plain, np.int64)].any(axis=1))
    before = _pinched(np.asarray(plain, np.int64)[near].reshape(-1, 3), n)
    while keep.any():
        rows = np.concatenate([near, m + np.flatnonzero(keep)])
        cur = np.asarray(out[rows], np.int64)
        worse = np.flatnonzero(_pinched(cur, n) & ~before & touched)
        if len(worse) == 0:
            break
        # faces around each pinched vertex
        flat = cur.ravel()
        at = np.isin(flat, worse)
        corner_face = np.flatnonzero(at) // 3
        corner_vertex = flat[at]
        order = np.argsort(corner_vertex, kind="stable")
        corner_face, corner_vertex = corner_face[order], corner_vertex[order]
        first = np.concatenate([[0], np.flatnonzero(np.diff(corner_vertex)) + 1])
        drop = set()
        for faces, v in zip(np.split(corner_face, first[1:]), corner_vertex[first].tolist()):
            drop.update(_stray_fans(cur, faces, v, rows, m))
        if not drop:
            break
        keep[np.asarray(sorted(drop), np.int64) - m] = False
    return np.concatenate([plain, new[keep].astype(plain.dtype if len(plain) else np.int32)])


def _stray_fans(cur, faces, v, rows, m):
    """Rows (into ``out``) of the new faces among ``faces`` (rows of ``cur``, the faces around
    vertex ``v``) in another fan of v than its old faces (with no old face: than its largest)."""
    tri = cur[faces]
    parent = list(range(len(faces)))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    by_corner = {}
    for i, t in enumerate(tri.tolist()):
        for w in t:
            if w != v:
                if w in by_corner:
                    parent[find(i)] = find(by_corner[w])
                else:
                    by_corner[w] = i
    root = [find(i) for i in range(len(faces))]
    old = [rows[f] < m for f in faces]
    main = {r for r, o in zip(root, old) if o}
    if not main:
        sizes = {}
        for r in root:
            sizes[r] = sizes.get(r, 0) + 1
        main = {max(sizes, key=sizes.get)}
    return [int(rows[f]) for f, r, o in zip(faces, root, old) if r not in main and not o]


def _over_a_layer(positions, triangles, first_new, thickness):
    """(k,) bool: new triangles (rows ``first_new:``) whose centre's normal segment, the
    largest ``thickness`` (n,) of its corners long each way, meets a triangle sharing no corner."""
    from ..spatial_grid import build_grid
    from .layers import _layer_kernel

    t = np.ascontiguousarray(triangles, dtype=np.int64)
    new = t[first_new:]
    a, b, c = (positions[new[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    normals = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
    centres = (a + b + c) / 3.0
    reach = thickness[new].max(axis=1)
    # only the triangles a segment can meet are binned (the new ones among them, last)
    near = _rows_near(positions, t[:first_new], centres, reach)
    t = np.concatenate([t[:first_new][near], new])
    grid = build_grid(positions, t)
    hit = np.zeros(len(new), np.bool_)
    _layer_kernel(np.ascontiguousarray(centres), np.arange(len(t) - len(new), len(t), dtype=np.int64),
                  np.ascontiguousarray(normals), np.ascontiguousarray(reach, dtype=np.float64), t,
                  grid.v0, grid.e1, grid.e2, grid.lo, grid.cell, grid.dims, grid.cell_start,
                  grid.cell_items, hit)
    return hit


def _rows_near(positions, triangles, probes, reach):
    """(m,) bool: the triangles that a segment of at most ``reach`` (k,) from one of ``probes``
    (k, 3) can meet, and a few more: those with a corner in a voxel (2 x the largest reach) next
    to a probe's, and every triangle with an edge longer than the largest reach. Binning only
    these for the layer kernel gives the same hits (4 M demo: the grids over all 6.2 M faces
    took 24 and 28 s)."""
    m = len(triangles)
    if m == 0 or len(probes) == 0:
        return np.zeros(m, np.bool_)
    size = 2.0 * max(float(np.max(reach)), 1e-12)
    t = np.asarray(triangles, np.int64)
    corners = positions[t]                                           # (m, 3, 3)
    longest = np.max(np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2), axis=1)
    # a triangle met within reach r <= size / 2 of a probe, with edges <= size / 2, has every
    # corner within size of the probe: in the probe's voxel or a neighbour
    lo = np.minimum(probes.min(axis=0), positions.min(axis=0))
    cells = np.floor((probes - lo) / size).astype(np.int64)
    dims = np.floor((positions.max(axis=0) - lo) / size).astype(np.int64) + 3
    offsets = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
    around = (cells[:, None, :] + offsets[None]).reshape(-1, 3) + 1
    keys = np.unique((around[:, 0] * dims[1] + around[:, 1]) * dims[2] + around[:, 2])
    used = np.unique(t)
    vc = np.floor((positions[used] - lo) / size).astype(np.int64) + 1
    mark = np.zeros(len(positions), np.bool_)
    mark[used] = np.isin((vc[:, 0] * dims[1] + vc[:, 1]) * dims[2] + vc[:, 2], keys)
    return mark[t].any(axis=1) | (longest > size / 2.0)





#: barycentric points a border triangle is checked at: its corners, edge midpoints and centre
_GAP_PROBES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [.5, .5, 0], [0, .5, .5], [.5, 0, .5],
                        [1 / 3, 1 / 3, 1 / 3]])


def uncovered_triangles(positions, kept, candidates, reach):
    """(k,) bool: the candidate triangles that no kept triangle lies over.

    A candidate is uncovered when the normal segment (``reach`` (k,) each way) at each of its
    corners, edge midpoints and centre meets no triangle of ``kept`` that shares no corner with
    it (the layer test of :func:`addon.core.fuse.double_layer_fraction`).

    With one-sided borders the higher-numbered station's triangles that reach into another
    station's region are dropped, on the premise that the other station's triangles cover that
    stretch. They do not always: ownership is decided from each station's side separately, so
    the regions' borders need not meet, and where the other station's triangles end short a
    slit opens, often wider than the zipper's reach (the bunny: bun_zipper covered within 1 mm
    99.55 % with both stations' triangles, 98.85 % one-sided). A dropped triangle that is
    uncovered is no second layer: the driver keeps it.

    Parameters
    ----------
    positions : (n, 3) float
    kept, candidates : (m, 3), (k, 3) int
    reach : (k,) float
    """
    from ..spatial_grid import build_grid
    from .layers import _layer_kernel

    kept = np.ascontiguousarray(kept, dtype=np.int64).reshape(-1, 3)
    cand = np.ascontiguousarray(candidates, dtype=np.int64).reshape(-1, 3)
    if len(cand) == 0 or len(kept) == 0:
        return np.ones(len(cand), np.bool_)
    positions = np.asarray(positions, dtype=np.float64)
    corners = positions[cand]                                   # (k, 3, 3)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = cross / np.maximum(np.linalg.norm(cross, axis=1), 1e-300)[:, None]
    s = len(_GAP_PROBES)
    probes = np.einsum("sj,kjd->ksd", _GAP_PROBES, corners).reshape(-1, 3)
    reach = np.asarray(reach, np.float64)
    kept = kept[_rows_near(positions, kept, probes, np.repeat(reach, s))]
    if len(kept) == 0:
        return np.ones(len(cand), np.bool_)
    grid = build_grid(positions, kept)
    # the kernel looks the probes' own triangles up in the same array as the grid's
    both = np.concatenate([kept, cand])
    hit = np.zeros(len(probes), np.bool_)
    _layer_kernel(np.ascontiguousarray(probes), np.repeat(np.arange(len(kept), len(both), dtype=np.int64), s),
                  np.ascontiguousarray(np.repeat(normals, s, axis=0)),
                  np.ascontiguousarray(np.repeat(np.asarray(reach, np.float64), s)), both,
                  grid.v0, grid.e1, grid.e2, grid.lo, grid.cell, grid.dims, grid.cell_start,
                  grid.cell_items, hit)
    return ~hit.reshape(-1, s).any(axis=1)
