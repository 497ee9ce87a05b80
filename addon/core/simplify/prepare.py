"""Before simplifying: which holes ``close_holes="auto"`` closes, and closing them; which small
parts a face target drops (:func:`_drop_small_parts`)."""

from __future__ import annotations

import math

import numpy as np

from ..holes import boundary_loops, close_small_holes
from ..quadric import njit, triangle_normal
from .options import DEFAULT_OPTIONS


def auto_hole_edges(m, target_ratio=None, target_count=None, options=DEFAULT_OPTIONS):
    """Largest hole (in border edges) that ``close_holes="auto"`` closes for a target.

    A hole whose rim is shorter than a few edges of the result cannot be kept anyway: the
    output's edges are about ``1 / sqrt(ratio)`` times the input's, so a rim of fewer than
    ``options.auto_hole_factor / sqrt(ratio)`` input edges spans less than that many output
    edges. Kept open, such holes (scanner dropouts) hold their rims until the face budget is
    spent on them and the rest of the surface turns into slivers between them (figures: the
    notes of ``tests/bench/bench_simplify.py``). Returns 0 (close nothing) without a face
    target.
    """
    if target_ratio is not None:
        ratio = float(target_ratio)
    elif target_count is not None and m > 0:
        ratio = int(target_count) / m
    else:
        return 0
    if not ratio < 1.0:
        return 0
    return int(min(options.auto_hole_max_edges,
                   options.auto_hole_factor / math.sqrt(max(ratio, 1e-12))))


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


@njit(cache=True, error_model="numpy")
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]  # path halving
        a = parent[a]
    return a


@njit(cache=True, error_model="numpy")
def _face_parts(T, n):
    """(m,) int32 label of each face's part: faces joined through shared edges (not through a
    lone shared vertex, where fans touch), for (m, 3) int32 triangles ``T`` on ``n`` vertices.

    Every edge is listed at its lower vertex (a counting sort, no global sort), the faces
    that list the same edge there are joined by union-find; the label is the part's lowest
    face."""
    m = T.shape[0]
    count = np.zeros(n + 1, np.int64)
    for t in range(m):
        for c in range(3):
            a = T[t, c]
            b = T[t, (c + 1) % 3]
            count[min(a, b) + 1] += 1
    for v in range(n):
        count[v + 1] += count[v]
    fill = count[:n].copy()
    other = np.empty(3 * m, np.int32)
    face = np.empty(3 * m, np.int32)
    for t in range(m):
        for c in range(3):
            a = T[t, c]
            b = T[t, (c + 1) % 3]
            lo = min(a, b)
            other[fill[lo]] = max(a, b)
            face[fill[lo]] = t
            fill[lo] += 1
    parent = np.arange(m).astype(np.int32)
    for v in range(n):
        for i in range(count[v], count[v + 1]):
            for j in range(i + 1, count[v + 1]):
                if other[i] == other[j]:
                    x = _find(parent, face[i])
                    y = _find(parent, face[j])
                    # the lower index becomes the root, so a root precedes its members
                    if x < y:
                        parent[y] = x
                    elif y < x:
                        parent[x] = y
    for t in range(m):
        # parent[t] <= t and every earlier face already points at its root
        parent[t] = parent[parent[t]]
    return parent


@njit(cache=True, error_model="numpy")
def _part_areas(P, T, label):
    """(m,) float64: the area of each part at its label (``label`` (m,) from
    :func:`_face_parts`, zero elsewhere), and the total area; no (m, 3, 3) corner array."""
    out = np.zeros(T.shape[0])
    total = 0.0
    for t in range(T.shape[0]):
        nx, ny, nz = triangle_normal(P, T, t)
        area = 0.5 * np.sqrt(nx * nx + ny * ny + nz * nz)
        out[label[t]] += area
        total += area
    return out, total


def _drop_small_parts(positions, triangles, target, factor, locked=None):
    """Drop the connected parts too small for a target of ``target`` faces.

    The result's faces cover on average ``total area / target``; a part under ``factor`` times
    that could get less than a face of its own, yet the simplifier never deletes a part's last
    face (a lone triangle is not collapsed). On a scan's mesh, the hundreds of specks (seat
    edges and far fragments seen through gaps) then keep one or two faces each and the large
    surfaces pay for them with faces that span tens of square metres across openings: on the
    20 k-point demo at 1 %, 204 of 227 parts are under half a result face, 3.8 % of the area
    (figures: the notes of ``tests/bench/bench_quality.py``). The largest part and every part
    with a ``locked`` (n,) bool vertex (a tile's border, where the part continues next door)
    are kept. Parts are joined through edges: a speck touching a wall at one vertex is a part
    of its own (the fan split would part them anyway).

    Parameters
    ----------
    positions : (n, 3) float64, triangles : (m, 3) int32
    target : int
        The face target (>= 1; nothing is dropped below that).
    factor : float
        0 drops nothing.

    Returns
    -------
    (triangles (m', 3) int32, parts dropped)
    """
    m = len(triangles)
    if factor <= 0.0 or target < 1 or m == 0:
        return triangles, 0
    T = np.ascontiguousarray(triangles, dtype=np.int32)
    face_part = _face_parts(T, len(positions))
    part_area, total = _part_areas(np.ascontiguousarray(positions, dtype=np.float64), T, face_part)
    is_part = np.zeros(m, bool)
    is_part[face_part] = True
    small = is_part & (part_area < factor * total / target)
    small[int(np.argmax(part_area))] = False
    if locked is not None and locked.any():
        at_locked = locked[triangles].any(axis=1)
        small[np.unique(face_part[at_locked])] = False
    if not small.any():
        return triangles, 0
    return triangles[~small[face_part]], int(small.sum())
