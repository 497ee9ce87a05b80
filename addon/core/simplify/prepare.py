"""Before simplifying: which holes ``close_holes="auto"`` closes, and closing them."""

from __future__ import annotations

import math

import numpy as np

from ..holes import boundary_loops, close_small_holes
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
