"""The exact stage: every live edge in a 4-ary min-heap keyed by its cost, popped cheapest first
(:func:`_heap_steps`), with lazy deletion by vertex versions.

A 4-ary min-heap of (cost, slot) rows, 16 bytes each, so the four children of a node share one
cache line; the edge itself (a, b and their versions at push time) sits in the pool row ``slot``
(E), and free pool rows are kept on a stack (F). The heap and pool have the same capacity, so a
free row exists whenever the heap has room. Bundles (``geom``, ``flags``, ``refs``, ``opts``,
``scratch``, ``heap``): see :mod:`.options`.
"""

from __future__ import annotations

import numpy as np

from ..quadric import borrow, njit
from .checks import _collapse_turn, _span_error
from .collapse import _collapse
from .costs import _edge_cost, _edge_cost_shared
from .options import (INF as _INF, MELAX, P_SPAN_HEAP, P_TURN_COS, P_TURN_PENALTY, QUADRIC,
                      REJECTED as _REJECTED)
from .topology import (_borrowed, _borrowed_scratch, _opened, _ring, _ring_buffer,
                       _ring_shared)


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
def _grown(H, E, F, size, state):
    """``(H, E, F)`` at twice the capacity: the first ``size`` heap rows and every pool row
    kept, the ``state[7]`` free rows still free and the new pool rows added to them (taken
    highest first, as :func:`_new_heap` hands them out)."""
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
    return H2, E2, F2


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
        k = np.int64(0)  # typed, not a literal: one signature of _sift_down (see _fill_heap)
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
            H, E, F = _grown(H, E, F, size, state)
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


@njit(cache=True, error_model="numpy")
def _all_edge_costs(opts, geom, flags, refs, blocks):
    """Cost of every live edge, each once from its lower endpoint, in ``blocks`` blocks of
    vertices (one after the other).

    Sequential: it runs once per heap build, on at most ``pass_switch_faces`` faces when the
    passes ran first (tens of milliseconds), and ``parallel=True`` made it the third most
    expensive kernel to compile on a fresh install (4.5 s of its own, plus the parallel
    machinery; ``tests/bench/bench_coldstart.py``). The blocks stay so that the edges come in
    the same order as before (the heap's ties, hence the result, do not change).

    Returns ``(start, cost, other)``: the edges of vertex v are ``(v, other[j])`` for j in
    ``start[v]:start[v + 1]`` with ``other[j] >= 0`` ((n + 1,) int64, (s,) float64 and int64;
    a vertex gets as many slots as it could have neighbours, twice its faces)."""
    (method, keep_boundary, params, P, Q, W, C, T, N0, tdead, vdead, version, moved, bnd, locked,
     R, tstart, tcount) = _opened(opts, geom, flags, refs)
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
    buf = _ring_buffer(tcount, np.int64(0), n)
    cnt = np.empty_like(buf)
    qbuf = np.empty(10)
    pbuf = np.empty(3)
    for block in range(blocks):
        for v in range(block * n // blocks, (block + 1) * n // blocks):
            if vdead[v] or tcount[v] == 0:
                continue
            j = start[v]
            nv = _ring_shared(v, T, tdead, R, tstart, tcount, buf, cnt)
            for i in range(nv):
                w = buf[i]
                if w < v:
                    continue
                c, keep, remove = _edge_cost_shared(v, w, cnt[i], method, keep_boundary, params,
                                                    P, Q, W, C, T, tdead, R, tstart, tcount,
                                                    locked, bnd, qbuf, pbuf)
                if c < _INF:
                    cost[j] = c
                    other[j] = w
                    j += 1
    return start, cost, other


@njit(cache=True, error_model="numpy")
def _fill_heap(heap, state, opts, geom, flags, refs, blocks):
    """(Re)build the heap from every live edge (costed by :func:`_all_edge_costs` in
    ``blocks`` blocks of vertices); returns the (possibly reallocated) ``heap``."""
    H, E, F = heap
    P = geom[0]
    vdead, version = flags[1], flags[2]
    start, costs, others = _all_edge_costs(opts, geom, flags, refs, blocks)
    n = P.shape[0]
    # everything in the heap is dropped: all pool rows become free
    cap = H.shape[0]
    for j in range(cap):
        F[j] = cap - 1 - j
    state[7] = cap
    # int64, not the literal 0: numba types a call from a loop as soon as it knows one type of
    # its arguments, so a counter that starts at a literal compiles the callee for the literal
    # too (two or three signatures of _grown and _sift_down, 17 s of a cold compile)
    size = np.int64(0)
    for v in range(n):
        for j in range(start[v], start[v + 1]):
            w = others[j]
            if w < 0:
                break
            if size >= H.shape[0]:
                # every row is taken (state[7] is 0): only the new ones are free
                H, E, F = _grown(H, E, F, size, state)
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
    return (H, E, F)


@njit(cache=True, error_model="numpy")
def _heap_steps(budget, target, opts, geom, flags, refs, heap, state, scratch, blocks):
    """Pop up to ``budget`` heap entries, stopping at ``target`` live faces. ``state``: see
    :data:`.options.STATE_FIELDS`. Returns ``(R, heap)``, both possibly reallocated."""
    method, keep_boundary, params = opts
    H, E, F = heap
    turn_cos, turn_penalty = params[P_TURN_COS], params[P_TURN_PENALTY]
    span_weight = params[P_SPAN_HEAP]
    params = borrow(params)
    Rown = refs[0]  # reallocated by _collapse and returned: never borrowed
    geom, flags, refs = _borrowed(geom, flags, refs)
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    mark, mark2, buf, buf2, buf3, qbuf, pbuf = _borrowed_scratch(scratch)
    state = borrow(state)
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
            H, E, F = _fill_heap((H, E, F), state, opts, geom, flags, (R, tstart, tcount),
                                 blocks)
            continue
        steps += 1
        slot = int(H[0, 1])
        key = H[0, 0]
        size = state[1] - 1
        H[0, 0] = H[size, 0]
        H[0, 1] = H[size, 1]
        state[1] = size
        _sift_down(H, np.int64(0), size)
        F[state[7]] = slot
        state[7] += 1
        if _stale(E, slot, version, vdead):
            continue
        a = E[slot, 0]
        b = E[slot, 1]
        cost, keep, remove = _edge_cost(a, b, method, keep_boundary, params, P, Q, W, C, T,
                                        tdead, R, tstart, tcount, locked, bnd, qbuf, pbuf)
        if cost == _INF:
            continue
        px, py, pz = pbuf[0], pbuf[1], pbuf[2]
        state[3] += 2
        turn = _collapse_turn(remove, keep, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount,
                              mark2, state[3], buf, buf2, mark, state[3] - 1, params,
                              qbuf)
        if turn == _REJECTED:
            continue
        if method == QUADRIC and span_weight > 0.0:
            cost += span_weight * _span_error(remove, keep, px, py, pz, P, Q, W, T, tdead, R,
                                              tstart, tcount, qbuf)
        if method == QUADRIC and turn_penalty > 0.0 and not (bnd[remove] or bnd[keep]):
            # evaluated lazily: the penalty only raises a cost, so an entry whose true cost is
            # above its key goes back with the true cost instead of collapsing now
            if turn < turn_cos:
                cost *= turn_penalty
        if method == QUADRIC and (span_weight > 0.0 or turn_penalty > 0.0):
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
        if method == MELAX:
            for i in range(nk):
                version[buf[i]] += 1
        for i in range(nk):
            w = buf[i]
            cost, kk, rr = _edge_cost(keep, w, method, keep_boundary, params, P, Q, W, C, T,
                                      tdead, R, tstart, tcount, locked, bnd, qbuf, pbuf)
            if cost < _INF:
                H, E, F = _push(H, E, F, state, keep, w, cost, version, vdead)
        if method == MELAX:
            for i in range(nk):
                w = buf[i]
                state[3] += 1
                nw = _ring(w, T, tdead, R, tstart, tcount, mark, state[3], buf3)
                for j in range(nw):
                    x = buf3[j]
                    if x == keep:
                        continue
                    cost, kk, rr = _edge_cost(w, x, method, keep_boundary, params, P, Q, W, C, T,
                                              tdead, R, tstart, tcount, locked, bnd, qbuf, pbuf)
                    if cost < _INF:
                        H, E, F = _push(H, E, F, state, w, x, cost, version, vdead)
    return Rown, (H, E, F)
