"""Applying one collapse to the flat arrays (:func:`_collapse`) and compacting the vertex -> face
lists when their spare room runs out (:func:`_compact_refs`)."""

from __future__ import annotations

import numpy as np

from ..quadric import njit
from .topology import _has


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
    R2 = np.empty(cap, np.int32)
    used = np.int64(0)  # not a literal: one signature of _copy_live (see heap._fill_heap)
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
