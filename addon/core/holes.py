"""Border loops of a triangle mesh and closing of small holes, on flat arrays.

A mesh is ``positions`` (n, 3) float64 plus ``triangles`` (m, 3) int32, counter-clockwise seen
from the side the normal points to (see :mod:`addon.core.mesh`). Meshed laser scans are riddled
with tiny holes (scanner dropouts); a simplifier that keeps every border spends most of its
faces on their rims, so :func:`close_small_holes` fills the small ones first.

A *border half-edge* is a directed edge ``a -> b`` of some face whose reverse ``b -> a`` is in no
face. Border half-edges chain into closed loops; a loop is listed in *hole order*, the reverse of
its half-edges, so that a new triangle ``(l[i], l[i + 1], x)`` is oriented like its neighbours::

        face above
      a ---------> b     a -> b is a border half-edge of the face above; the filling
        \\  hole  /       triangle (b, a, x) runs b -> a. Hole order: ..., b, a, x, ...
          \\    /
            x

Holes are filled by ear clipping (Meisters 1975; Eberly, "Triangulation by Ear Clipping", 2002)
in the plane of the loop's area vector (as Blender's ``BLI_polyfill_calc`` projects a polygon
onto its normal), cutting the ear with the smallest largest angle in 3D first. No vertex is
added. All loops of one length are clipped together, one vectorised step per ear; Liepa's
(2003) dynamic programming would find better fills of big holes, but these holes are small.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import mesh as meshutil


@njit(cache=True, inline="always")
def _proper(t, f):
    return t[f, 0] != t[f, 1] and t[f, 1] != t[f, 2] and t[f, 2] != t[f, 0]


@njit(cache=True)
def _outgoing(t, n_vertices):
    """CSR of the half-edges of the proper faces of ``t`` (m, 3) by tail (faces that repeat a
    vertex are left out): ``heads[start[a]:start[a + 1]]`` are the heads of the half-edges
    leaving vertex a (start (n + 1,), heads (<= 3m,) int64)."""
    start = np.zeros(n_vertices + 1, np.int64)
    for f in range(t.shape[0]):
        if not _proper(t, f):
            continue
        for s in range(3):
            start[t[f, s] + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    heads = np.empty(start[n_vertices], np.int64)
    for f in range(t.shape[0]):
        if not _proper(t, f):
            continue
        for s in range(3):
            a = t[f, s]
            heads[fill[a]] = t[f, (s + 1) % 3]
            fill[a] += 1
    return start, heads


@njit(cache=True)
def _attached_loops(t, loop_of_vertex, n_loops):
    """(l,) bool: the loops with a face of ``t`` (m, 3) that has a corner on them and a corner
    off them (on no loop or on another one); ``loop_of_vertex`` (n,) int64, -1: none."""
    attached = np.zeros(n_loops, np.bool_)
    for f in range(t.shape[0]):
        a = loop_of_vertex[t[f, 0]]
        b = loop_of_vertex[t[f, 1]]
        c = loop_of_vertex[t[f, 2]]
        if (a < 0 and b < 0 and c < 0) or (a == b and b == c):
            continue
        if a >= 0:
            attached[a] = True
        if b >= 0:
            attached[b] = True
        if c >= 0:
            attached[c] = True
    return attached


@njit(cache=True)
def _border_kernel(t, start, heads):
    """The half-edges a -> b of the proper faces of ``t`` (m, 3) whose reverse b -> a is in no
    face: (tails, heads) (b,) int64 in face order, every use of such a half-edge listed."""
    m = t.shape[0]
    flag = np.zeros(3 * m, np.bool_)
    count = 0
    for f in range(m):
        if not _proper(t, f):
            continue
        for s in range(3):
            a = t[f, s]
            b = t[f, (s + 1) % 3]
            twin = False
            for p in range(start[b], start[b + 1]):
                if heads[p] == a:
                    twin = True
                    break
            if not twin:
                flag[3 * f + s] = True
                count += 1
    tails_out = np.empty(count, np.int64)
    heads_out = np.empty(count, np.int64)
    k = 0
    for e in range(3 * m):
        if flag[e]:
            f = e // 3
            s = e - 3 * f
            tails_out[k] = t[f, s]
            heads_out[k] = t[f, (s + 1) % 3]
            k += 1
    return tails_out, heads_out


@njit(cache=True)
def _has_edge_kernel(start, heads, a, b):
    """(q,) bool: whether the undirected edge a[i] - b[i] is a face's (CSR from :func:`_outgoing`)."""
    out = np.zeros(len(a), np.bool_)
    for i in range(len(a)):
        x, y = a[i], b[i]
        for p in range(start[x], start[x + 1]):
            if heads[p] == y:
                out[i] = True
                break
        if out[i]:
            continue
        for p in range(start[y], start[y + 1]):
            if heads[p] == x:
                out[i] = True
                break
    return out


def _border_halfedges(triangles: np.ndarray, n_vertices: int):
    """Border half-edges of a mesh and its half-edges by tail vertex.

    Returns
    -------
    tails, heads : (b,) int64, border half-edge ``tails[i] -> heads[i]`` (one entry per use,
        so a half-edge of two faces whose reverse is in none is listed twice), in the order
        of ``(min * n + max) * 2 + (tail > head)``.
    edges : (start (n + 1,), heads (3m,)) int64, the faces' half-edges as CSR by tail, for
        membership tests (:func:`_has_edge`).

    One pass over the half-edges against the CSR (a few heads per vertex), not a sort of all
    3m edge keys (the 4 M fusion: 1.7 of the hole closing's 2.7 s was that sort).
    """
    t = np.ascontiguousarray(triangles)
    start, heads = _outgoing(t, int(n_vertices))
    tails_b, heads_b = _border_kernel(t, start, heads)
    code = (np.minimum(tails_b, heads_b) * n_vertices + np.maximum(tails_b, heads_b)) * 2 \
        + (tails_b > heads_b)
    order = np.argsort(code, kind="stable")
    return tails_b[order], heads_b[order], (start, heads)


def _has_edge(edges, a, b, n_vertices):
    """(…) bool: True where the undirected edge a - b is used by a face (``edges`` from
    :func:`_border_halfedges`)."""
    a = np.asarray(a, np.int64)
    shape = a.shape
    found = _has_edge_kernel(edges[0], edges[1], a.ravel(), np.asarray(b, np.int64).ravel())
    return found.reshape(shape)


def _walk_loops(tails: np.ndarray, heads: np.ndarray, n_vertices: int):
    """Chain border half-edges into closed loops.

    Returns
    -------
    loop_vertices : (s,) int64, the tails of every loop's half-edges in border order, loop after
        loop (reverse each loop for hole order).
    loop_sizes : (l,) int64
    """
    n_out = np.bincount(tails, minlength=n_vertices)
    n_in = np.bincount(heads, minlength=n_vertices)
    # a vertex where two border loops touch (bow tie) has no single next edge: skip its loops
    bad = (n_out > 1) | (n_in > 1)
    out_edge = np.full(n_vertices, -1, np.int64)
    good = ~(bad[tails] | bad[heads])
    out_edge[tails[good]] = np.flatnonzero(good)
    succ = out_edge[heads]
    succ[~good] = -1
    # plain walk on lists: border edges are few compared with faces
    succ_list, good_list = succ.tolist(), good.tolist()
    seen = [False] * len(succ_list)
    order, sizes = [], []
    for start in range(len(succ_list)):
        if seen[start] or not good_list[start]:
            continue
        cycle, e = [], start
        while e >= 0 and not seen[e]:
            seen[e] = True
            cycle.append(e)
            e = succ_list[e]
        if e == start:  # closed; otherwise a chain ending at a skipped vertex
            order.extend(cycle)
            sizes.append(len(cycle))
    return tails[np.asarray(order, np.int64)], np.asarray(sizes, np.int64)


def boundary_loops(triangles: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """Closed border loops of a triangle mesh.

    Parameters
    ----------
    triangles : (m, 3) int
        Vertex indices, counter-clockwise. Faces that repeat a vertex are ignored.
    n_vertices : int

    Returns
    -------
    loops : list of (k,) int64
        One array per closed loop, its vertices in hole order (the reverse of the border
        half-edges), so a triangle ``(l[i], l[(i + 1) % k], x)`` filling it is oriented like its
        neighbours. Loops through a vertex with more than one outgoing (or incoming) border
        half-edge (a bow tie, non-manifold) are left out: they cannot be ordered unambiguously.
        Loops come in the order of their first border half-edge in sorted edge order.
    """
    triangles = meshutil.check_triangles(triangles, n_vertices, "boundary_loops")
    tails, heads, _ = _border_halfedges(triangles, n_vertices)
    vertices, sizes = _walk_loops(tails, heads, n_vertices)
    if len(sizes) == 0:
        return []
    return [loop[::-1].copy() for loop in np.split(vertices, np.cumsum(sizes)[:-1])]


def _plane_coordinates(points: np.ndarray):
    """2D coordinates of loops in the plane of their area vector.

    points : (L, k, 3) float64, loops in hole order. Returns ``uv`` (L, k, 2), each loop centred
    and scaled to a unit size, counter-clockwise seen from its area vector, and ``flat`` (L,)
    bool, True where the area vector vanishes (no plane to fill in).
    """
    rel = points - points.mean(axis=1, keepdims=True)
    size = np.abs(rel).max(axis=(1, 2))
    rel /= np.where(size > 0, size, 1.0)[:, None, None]
    normal = np.cross(rel, np.roll(rel, -1, axis=1)).sum(axis=1)  # twice the area vector
    length = np.linalg.norm(normal, axis=1)
    flat = length <= 1e-12
    normal /= np.where(flat, 1.0, length)[:, None]
    # u along the axis the normal leans least on; v = normal x u makes (u, v, normal) right-handed
    axis = np.eye(3)[np.argmin(np.abs(normal), axis=1)]
    u = np.cross(normal, axis)
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
    v = np.cross(normal, u)
    return np.stack([np.einsum("lkd,ld->lk", rel, u), np.einsum("lkd,ld->lk", rel, v)], -1), flat


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _cos_largest_angle(p, q, r):
    """Cosine of the largest angle of triangles (..., 3) p, q, r: larger is better shaped."""
    sides = np.stack([((q - r) ** 2).sum(-1), ((r - p) ** 2).sum(-1), ((p - q) ** 2).sum(-1)], -1)
    sides.sort(axis=-1)
    s0, s1, s2 = sides[..., 0], sides[..., 1], sides[..., 2]
    # law of cosines at the corner facing the longest side
    return (s0 + s1 - s2) / np.maximum(2 * np.sqrt(s0 * s1), 1e-300)


def _clip_ears(positions, loops, uv, codes, n_vertices):
    """One ear-clipping step for loops of one length k > 3.

    loops : (L, k) int64 hole order, uv : (L, k, 2). Returns the ear triangles (L, 3), which
    rows had a valid ear (L,) bool, and the loops and uv with the ear's tip removed.
    """
    L, k = loops.shape
    prev, nxt = np.roll(loops, 1, axis=1), np.roll(loops, -1, axis=1)
    a, b, c = np.roll(uv, 1, axis=1), uv, np.roll(uv, -1, axis=1)
    # convex corners only: counter-clockwise in the loop's plane, not (nearly) straight
    valid = _cross2(b - a, c - a) > 1e-12
    # no other corner of the loop may lie inside or on the ear (inclusive test), else the cut
    # would cross the rest of the hole
    p = uv[:, None, :, :]                                      # (L, 1, k, 2) every corner
    A, B, C = a[:, :, None], b[:, :, None], c[:, :, None]      # (L, k, 1, 2) every ear
    inside = ((_cross2(B - A, p - A) >= 0) & (_cross2(C - B, p - B) >= 0)
              & (_cross2(A - C, p - C) >= 0))
    idx = np.arange(k)
    own = (idx[None, :] == idx[:, None]) | (idx[None, :] == (idx[:, None] - 1) % k) \
        | (idx[None, :] == (idx[:, None] + 1) % k)             # (k ears, k corners)
    valid &= ~(inside & ~own).any(axis=2)
    # the new edge prev -> next must not be in the mesh already (it would be used three times)
    valid &= ~_has_edge(codes, prev, nxt, n_vertices)
    # best shape: smallest largest angle. A quad's ear fixes its other half too, so there score
    # the worse of the two: cutting along the wrong diagonal of a bent quad leaves a sliver
    score = _cos_largest_angle(positions[prev], positions[loops], positions[nxt])
    if k == 4:
        opposite = np.roll(loops, 2, axis=1)
        valid &= _cross2(c - a, np.roll(uv, 2, axis=1) - a) > 1e-12
        score = np.minimum(score, _cos_largest_angle(positions[nxt], positions[opposite],
                                                     positions[prev]))
    best = np.argmax(np.where(valid, score, -np.inf), axis=1)
    rows = np.arange(L)
    ok = valid[rows, best]
    ears = np.stack([prev[rows, best], loops[rows, best], nxt[rows, best]], -1)
    keep = np.ones((L, k), bool)
    keep[rows, best] = False
    return ears, ok, loops[keep].reshape(L, k - 1), uv[keep].reshape(L, k - 1, 2)


def _faces_in(faces, triangles, n_vertices):
    """(k,) bool: True where ``faces[i]`` has the corners of some row of ``triangles`` (any order)."""
    def key(t):
        t = np.sort(np.asarray(t, np.int64), axis=1)
        return (t[:, 0] * n_vertices + t[:, 1]) * n_vertices + t[:, 2]
    faces = np.asarray(faces).reshape(-1, 3)
    triangles = np.asarray(triangles).reshape(-1, 3)
    if len(faces) == 0 or len(triangles) == 0:
        return np.zeros(len(faces), bool)
    # only a triangle whose three corners are all corners of the (few) faces can repeat one:
    # sorting every triangle (or np.unique of rows beyond 2**21 vertices) took 27 of the 4 M
    # fusion's 92 s
    corner = np.zeros(n_vertices, bool)
    corner[faces.ravel()] = True
    triangles = triangles[corner[triangles].all(axis=1)]
    if len(triangles) == 0:
        return np.zeros(len(faces), bool)
    # n < 2**21 keeps the key in int64; beyond, fall back to row comparison of sorted corners
    if n_vertices < 2 ** 21:
        have = np.sort(key(triangles))
        k = key(faces)
        pos = np.minimum(np.searchsorted(have, k), len(have) - 1)
        return have[pos] == k
    have = np.unique(np.sort(np.asarray(triangles, np.int64), axis=1), axis=0)
    rows = np.sort(np.asarray(faces, np.int64), axis=1)
    both = np.concatenate([have, rows])
    _, inv, counts = np.unique(both, axis=0, return_inverse=True, return_counts=True)
    return counts[inv.ravel()[len(have):]] > 1


def close_small_holes(positions: np.ndarray, triangles: np.ndarray, max_edges: int):
    """Close every hole bounded by at most ``max_edges`` border edges, adding faces only.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
        Counter-clockwise vertex indices. Faces that repeat a vertex are ignored when finding
        borders (the simplifier drops them first).
    max_edges : int
        Largest hole to close, in border edges; below 3 nothing is closed.

    Returns
    -------
    triangles : (m', 3) int32
        A new array: the input faces first, unchanged and in order, then the new ones, grouped by
        hole and oriented like their neighbours. No vertex is added.
    n_closed : int
        Number of holes closed.

    Notes
    -----
    A loop is left open when it outlines a whole fragment (a lone triangle or strip, every face
    at its vertices lying on it: filling it would make a flat double-sided pillow), when it
    passes a bow-tie border vertex, when it has no plane (zero area vector), or when ear
    clipping runs out of ears: convex in the loop's plane, no other corner inside, new edge not
    already in the mesh. So a manifold, consistently oriented mesh stays so. The inputs are not
    modified.

    Raises
    ------
    ValueError
        On a bad shape, NaN or infinite positions, or an index out of range.
    """
    positions = meshutil.check_positions(positions, "close_small_holes")
    n = len(positions)
    triangles = meshutil.check_triangles(triangles, n, "close_small_holes")
    max_edges = int(max_edges)
    if max_edges < 3 or len(triangles) == 0:
        return triangles.copy(), 0
    tails, heads, codes = _border_halfedges(triangles, n)
    if len(tails) == 0:  # closed mesh
        return triangles.copy(), 0
    vertices, sizes = _walk_loops(tails, heads, n)
    if len(sizes) == 0:  # border half-edges that chain into no loop (non-manifold rims)
        return triangles.copy(), 0
    offsets = np.r_[0, np.cumsum(sizes)[:-1]]
    # No hole is longer than the longest border loop: the clipping loop below runs once per
    # length, so an uncapped limit of 10**8 ran for minutes on a ten-face mesh.
    max_edges = min(max_edges, int(sizes.max()))

    # a loop that is a whole fragment's outline (a lone triangle, a lone strip: every face at
    # its vertices has all its corners on it) would become a flat double-sided pillow; a hole
    # has faces reaching off the loop. Loops share no vertex (each vertex has at most one
    # outgoing border half-edge), so a vertex names its loop.
    wanted = np.flatnonzero((sizes >= 3) & (sizes <= max_edges))
    loop_of_vertex = np.full(n, -1, np.int64)
    for k in np.unique(sizes[wanted]):
        ids = wanted[sizes[wanted] == k]
        loop_of_vertex[vertices[offsets[ids, None] + np.arange(k)]] = ids[:, None]
    fragment = ~_attached_loops(triangles, loop_of_vertex, len(sizes))

    failed = fragment.copy()
    new_faces, new_loops = [], []
    group = np.zeros((0, max_edges), np.int64)    # loops being clipped, all of length k
    group_uv = np.zeros((0, max_edges, 2))
    group_ids = np.zeros(0, np.int64)
    for k in range(max_edges, 2, -1):
        ids = wanted[(sizes[wanted] == k) & ~fragment[wanted]]
        if len(ids):
            fresh = vertices[offsets[ids, None] + np.arange(k)][:, ::-1]  # hole order
            uv, flat = _plane_coordinates(positions[fresh])
            failed[ids[flat]] = True
            group = np.concatenate([group, fresh[~flat]])
            group_uv = np.concatenate([group_uv, uv[~flat]])
            group_ids = np.concatenate([group_ids, ids[~flat]])
        if len(group) == 0:
            group, group_uv = group[:, :k - 1], group_uv[:, :k - 1]
            continue
        if k == 3:  # the last triangle of each hole: all its edges are already the loop's
            new_faces.append(group)
            new_loops.append(group_ids)
            break
        ears, ok, group, group_uv = _clip_ears(positions, group, group_uv, codes, n)
        failed[group_ids[~ok]] = True
        new_faces.append(ears[ok])
        new_loops.append(group_ids[ok])
        group, group_uv, group_ids = group[ok], group_uv[ok], group_ids[ok]

    if not new_faces:
        return triangles.copy(), 0
    faces = np.concatenate(new_faces)
    loops = np.concatenate(new_loops)
    # a lone triangle hanging at a vertex inside another fan is attached by that fan, yet its
    # outline's fill is itself reversed (seen on the zippered bunny: 2 duplicate faces); a hole
    # whose fill repeats an existing face is no hole
    failed[loops[_faces_in(faces, triangles, n)]] = True
    keep = ~failed[loops]
    order = np.argsort(loops[keep], kind="stable")  # group each hole's faces together
    added = faces[keep][order].astype(np.int32)
    n_closed = len(np.unique(loops[keep]))
    return np.concatenate([triangles, added]), n_closed
