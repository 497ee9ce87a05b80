"""Passes for the bulk of a big reduction (quadric and Melax).

A global heap pays ~10 pops per collapse (every collapse leaves the old entries of both
endpoints stale) and each pop walks a multi-megabyte heap: on 2 M faces that is memory bound
and several times slower than fast-simplification. For the bulk of a big reduction the driver
therefore runs passes (meshoptimizer's scheme): every live vertex proposes its cheapest edge
(:func:`_candidates_block` for each block of vertices, in threads, then
:func:`_candidates_collect` and :func:`_redo_block`, in threads), the proposals are sorted once, and the pass applies them cheapest
first (:func:`_blocks_plan`, :func:`_apply_block` for each range of vertices, in threads, and
:func:`_blocks_finish`; then :func:`_pass_apply` for those across ranges), skipping
any whose endpoint already changed in this pass, up to an error goal. An edge whose endpoints
are both untouched has exactly the cost it was sorted by (its two quadrics did not change) and
every other check runs on the live mesh, so a pass differs from the heap only in not seeing
the new, cheaper-than-later edges around a kept vertex until the next pass. The last part of
the reduction, where order matters most, still runs on the exact heap. Bundles: see
:mod:`.options`.
"""

from __future__ import annotations

import numpy as np

from ..quadric import borrow, njit
from .checks import _collapse_turn, _roles, _span_error
from .collapse import _collapse, _compact_refs
from .costs import _edge_cost, _edge_cost_shared, _quadric_edge
from .options import (INF as _INF, P_COLOR_W2, P_SPAN_PASS, QUADRIC as _QUADRIC,
                      REJECTED as _REJECTED)
from .topology import _borrowed, _borrowed_scratch, _opened, _ring_buffer, _ring_shared, _shared

# The applying loops below make two calls per proposal with about 15 arrays each; numba passes
# every array as its whole struct, which cost more than the work inside (the notes of
# tests/bench/bench_simplify.py). These are the same two functions inlined into the pass
# kernels only (the heap and the sweep keep calling them, so their compile does not grow).
_collapse_turn_inline = njit(cache=True, error_model="numpy",
                             inline="always")(_collapse_turn.py_func)
_collapse_inline = njit(cache=True, error_model="numpy", inline="always")(_collapse.py_func)


@njit(cache=True, error_model="numpy")
def _borrowed_work(work):
    """A pass's ``work`` bundle (see :func:`_candidates_block`) with every array borrowed."""
    best, other, bkeep, low_cost, low_from = work
    return (borrow(best), borrow(other), borrow(bkeep), borrow(low_cost), borrow(low_from))


@njit(cache=True, error_model="numpy", inline="always")
def _placement(a, o, method, keep_boundary, color_w2, P, Q, W, C, T, tdead, R, tstart, tcount,
               locked, bnd, bkeep):
    """The kept vertex, removed vertex and new position of the proposal ``(a, o)`` of a pass,
    both ends untouched since it was costed: ``(keep, remove, x, y, z)``.

    Quadric: costed again, from the lower end as the costing did (:func:`_quadric_edge` on the
    same quadrics, positions, border flags and face count gives the same keep and position to
    the last bit), so a pass stores no keep and position per vertex (32 bytes a vertex).
    Melax: the keep the costing stored in ``bkeep``, the new position is the kept vertex's own
    (it never moves a vertex). Inlined into the applying loops."""
    if method == _QUADRIC:
        e0 = min(a, o)
        e1 = max(a, o)
        shared = _shared(e0, e1, T, tdead, R, tstart, tcount)
        role = _roles(e0, e1, shared, locked, bnd, keep_boundary)
        cost, keep, remove, x, y, z = _quadric_edge(e0, e1, role, P, Q, W, C, color_w2)
        return keep, remove, x, y, z
    keep = np.int64(bkeep[a])
    remove = np.int64(o) if keep == a else np.int64(a)
    return keep, remove, P[keep, 0], P[keep, 1], P[keep, 2]


@njit(cache=True, error_model="numpy", nogil=True)
def _candidates_block(block, opts, geom, flags, refs, work):
    """The edge costs of one block of vertices for :func:`_candidates_collect` (one call per
    block, each in a thread of its own: it releases the GIL).

    The edge costs are the bulk of a pass and independent: the vertices are cut into
    ``blocks`` contiguous blocks and every edge is costed once, by the block of its lower
    endpoint. That endpoint keeps its cheapest (upper) edge in ``best, other`` ((n,) float64,
    (n,) int32) and, for Melax, the vertex it keeps in ``bkeep`` ((n,) int32; (0,) for the
    quadric, whose keep and position the applying loops cost again, see :func:`_placement`);
    the cheapest edge seen from below is kept per block in ``low_cost, low_from`` ((blocks, n)
    float64 and int32, no two blocks write the same row). ``work`` is ``(best, other, bkeep,
    low_cost, low_from)``; the number of blocks is its rows. Threads rather than ``parallel=True``: the same speed, and a parallel
    kernel cost several times its compile time on a fresh install
    (``tests/bench/bench_coldstart.py``).
    """
    (method, keep_boundary, params, P, Q, W, C, T, N0, tdead, vdead, version, moved, bnd, locked,
     R, tstart, tcount) = _opened(opts, geom, flags, refs)
    best, other, bkeep, low_cost, low_from = _borrowed_work(work)
    n = P.shape[0]
    blocks = low_cost.shape[0]
    lo = block * n // blocks
    hi = (block + 1) * n // blocks
    buf = _ring_buffer(tcount, lo, hi)
    cnt = np.empty_like(buf)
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
        nv = _ring_shared(v, T, tdead, R, tstart, tcount, buf, cnt)
        for i in range(nv):
            w = buf[i]
            if w < v:
                continue  # each edge once, from its lower endpoint
            cost, keep, remove = _edge_cost_shared(v, w, cnt[i], method, keep_boundary, params,
                                                   P, Q, W, C, T, tdead, R, tstart, tcount,
                                                   locked, bnd, qbuf, pbuf)
            if cost < best[v]:
                best[v] = cost
                other[v] = w
                if method != _QUADRIC:
                    bkeep[v] = keep
            if cost < lc[w]:
                lc[w] = cost
                lf[w] = v


@njit(cache=True, error_model="numpy")
def _candidates_collect(opts, geom, flags, refs, work, props):
    """Cheapest collapsible edge of every live vertex: proposal ``k`` is the edge ``(ca[k],
    other[ca[k]])`` at cost ``ccost[k]`` (Melax: keeping ``bkeep[ca[k]]``); returns ``(count,
    redo)``. Runs after :func:`_candidates_block` for every block: merges the blocks' edges
    seen from below. Ties go to the lower vertex, as a sequential scan would, so the result
    does not depend on the number of blocks. ``props`` is ``(ccost, ca)`` ((n,) float64 and
    int32); the other end and keep stay in the per-vertex ``work`` arrays (the pass's bundle
    ``props`` is ``(ccost, ca, other, bkeep)``). Melax only: the ``redo`` proposals listed in
    ``low_from[0, :redo]`` (an edge seen from below that its lower end did not propose) have
    no keep yet: :func:`_redo_block` costs them again, in threads (the quadric's keep and
    position are costed again where the proposal is applied, :func:`_placement`).
    """
    (method, keep_boundary, params, P, Q, W, C, T, N0, tdead, vdead, version, moved, bnd, locked,
     R, tstart, tcount) = _opened(opts, geom, flags, refs)
    best, other, bkeep, low_cost, low_from = _borrowed_work(work)
    n = P.shape[0]
    blocks = low_cost.shape[0]
    ccost, ca = borrow(props[0]), borrow(props[1])
    # merge: the cheapest edge from below (blocks in vertex order, so ties keep the lowest v),
    # then the vertex's own upper edges, which lose ties to it
    for v in range(n):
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
            if method != _QUADRIC:
                bkeep[v] = -2  # from below: the keep is not at v
    k = 0
    redo = 0
    for v in range(n):
        w = other[v]
        if w < 0 or (w < v and other[w] == v):
            continue  # no edge, or the same edge already proposed by w
        ccost[k] = best[v]
        ca[k] = v
        if method != _QUADRIC and bkeep[v] == -2:
            # an edge from below that its lower endpoint did not propose: costed again
            # (_redo_block) so that the proposal carries its keep; low_from's first row is
            # free now and lists these proposals
            low_from[0, redo] = k
            redo += 1
        k += 1
    return k, redo


@njit(cache=True, error_model="numpy", nogil=True)
def _redo_block(block, blocks, redo, opts, geom, flags, refs, work, props):
    """Cost again, for their keep (Melax), the proposals :func:`_candidates_collect` listed in
    ``low_from[0, :redo]`` (edges seen from below), block ``block`` of ``blocks`` of that list;
    one call per block, each in a thread of its own (it releases the GIL)."""
    (method, keep_boundary, params, P, Q, W, C, T, N0, tdead, vdead, version, moved, bnd, locked,
     R, tstart, tcount) = _opened(opts, geom, flags, refs)
    best, other, bkeep, low_cost, low_from = _borrowed_work(work)
    ca = borrow(props[1])
    qbuf = np.empty(10)
    pbuf = np.empty(3)
    for j in range(block * redo // blocks, (block + 1) * redo // blocks):
        v = np.int64(ca[low_from[0, j]])
        cost, keep, remove = _edge_cost(np.int64(other[v]), v, method, keep_boundary, params, P,
                                        Q, W, C, T, tdead, R, tstart, tcount, locked, bnd, qbuf,
                                        pbuf)
        bkeep[v] = keep


@njit(cache=True, error_model="numpy")
def _pass_apply(order, props, error_goal, goal, target, opts, geom, flags, refs, state, scratch,
                touched, pass_id):
    """Apply the sorted proposals ``order`` of one pass, up to ``goal`` collapses, the cost
    ``error_goal`` or ``target`` live faces; returns ``(R, collapses made)``. ``touched`` (n,)
    int32: the pass that last kept each vertex (``pass_id`` is this one)."""
    method, keep_boundary, params = opts
    span_weight = params[P_SPAN_PASS]
    color_w2 = params[P_COLOR_W2]
    params = borrow(params)
    Rown = refs[0]  # reallocated by _collapse and returned: never borrowed
    geom, flags, refs = _borrowed(geom, flags, refs)
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    mark, mark2, buf, buf2, buf3, qbuf, pbuf = _borrowed_scratch(scratch)
    ccost, ca, other, bkeep = props
    state, touched, order, ccost = borrow(state), borrow(touched), borrow(order), borrow(ccost)
    ca, other, bkeep = borrow(ca), borrow(other), borrow(bkeep)
    made = 0
    for j in range(order.shape[0]):
        i = order[j]
        if ccost[i] > error_goal or made >= goal or state[2] <= target:
            break
        a = np.int64(ca[i])
        b = np.int64(other[a])
        if vdead[a] or vdead[b] or touched[a] == pass_id or touched[b] == pass_id:
            continue
        # both ends are untouched in this pass, so their quadrics, positions, border flags and
        # shared faces are those the proposal saw: its cost, kept vertex and position still hold
        keep, remove, px, py, pz = _placement(a, b, method, keep_boundary, color_w2, P, Q, W, C,
                                              T, tdead, R, tstart, tcount, locked, bnd, bkeep)
        state[3] += 2
        if _collapse_turn_inline(remove, keep, px, py, pz, P, Q, W, T, N0, tdead, R, tstart,
                                 tcount, mark2, state[3], buf, buf2, mark, state[3] - 1, params,
                                 qbuf) == _REJECTED:
            continue
        if span_weight > 0.0 and ccost[i] + span_weight * _span_error(
                remove, keep, px, py, pz, P, Q, W, T, tdead, R, tstart, tcount,
                qbuf) > error_goal:
            continue  # the span makes it dearer than this pass takes: a later pass sees it
        Rown = _collapse_inline(remove, keep, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                                moved, Rown, tstart, tcount, state)
        R = borrow(Rown)
        touched[keep] = pass_id
        made += 1
    return Rown, made


@njit(cache=True, error_model="numpy", inline="always")
def _inside(a, b, lo, hi, T, tdead, R, tstart, tcount):
    """True when every live face around ``a`` and ``b`` has all its vertices in [lo, hi).
    Inlined (one call per proposal)."""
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


@njit(cache=True, error_model="numpy")
def _blocks_plan(order, props, error_goal, goal, geom, flags, refs, state, blocks):
    """Deal the proposals ``order`` of one pass to ``blocks`` ranges of vertices for
    :func:`_apply_block`; returns ``(R, plan)``.

    The vertices are cut into ``blocks`` ranges of indices (scans and most meshes number their
    vertices along the surface, so a range is a patch). A block applies, in the pass's order,
    the proposals whose every face around both ends lies inside its range: no other block
    reads or writes those faces and vertices, so the blocks run at the same time without
    locks. Each block appends face lists to its own stretch of ``R`` (made room for here,
    compacting ``R`` first when short) and stamps ``mark`` only at its own vertices. The others
    (across a seam, or when a block's share ``goal`` is spent) come back from
    :func:`_blocks_finish` as deferred, in order, for :func:`_pass_apply`. ``blocks`` is fixed
    (not the thread count), so the result is the same on every machine. ``plan``: ``(count,
    listed, need, quota, bstate, deferred, deferred_count, base_stamp)`` (int64 arrays; the
    last is (2,): the fill of ``R`` the blocks start from and the stamp they count from)."""
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    ccost, ca, other = props[0], props[1], props[2]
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
    listed = np.empty(k, np.int32)
    fill = count[:blocks].copy()
    need = np.zeros(blocks + 1, np.int64)
    for j in range(order.shape[0]):
        i = order[j]
        if ccost[i] <= error_goal:
            b = ca[i] * blocks // n
            listed[fill[b]] = j
            fill[b] += 1
            need[b + 1] += tcount[ca[i]] + tcount[other[ca[i]]]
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
    deferred = np.empty(k, np.int32)
    stamp0 = state[3]
    base_stamp = np.array([base, stamp0], np.int64)
    return R, (count, listed, need, quota, bstate, deferred, deferred_count, base_stamp)


@njit(cache=True, error_model="numpy", nogil=True)
def _apply_block(b, order, props, error_goal, opts, geom, flags, refs, scratch, touched,
                 pass_id, plan):
    """Apply block ``b``'s share of a pass (see :func:`_blocks_plan`; ``refs`` holds the ``R``
    it returned). One call per block, each in a thread of its own (it releases the GIL); the
    blocks touch disjoint faces and vertices. Of ``scratch`` only the stamps are used (each
    block has its own ring buffers)."""
    # everything borrowed (no reference counts in the per-proposal work): the blocks never
    # reallocate R (the plan made room), so nothing borrowed is returned
    (method, keep_boundary, params, P, Q, W, C, T, N0, tdead, vdead, version, moved, bnd, locked,
     R, tstart, tcount) = _opened(opts, geom, flags, refs)
    color_w2 = params[P_COLOR_W2]
    mark, mark2 = borrow(scratch[0]), borrow(scratch[1])
    ccost, ca, other, bkeep = props
    ccost, ca, other, bkeep = borrow(ccost), borrow(ca), borrow(other), borrow(bkeep)
    order, touched = borrow(order), borrow(touched)
    count, listed, need, quota, bstate, deferred, deferred_count, base_stamp = plan
    listed, deferred, bstate = borrow(listed), borrow(deferred), borrow(bstate)
    span_weight = params[P_SPAN_PASS]
    base, stamp0 = base_stamp[0], base_stamp[1]
    n = P.shape[0]
    blocks = quota.shape[0]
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
        a = np.int64(ca[i])
        o = np.int64(other[a])
        if o < lo or o >= hi:
            deferred[count[b] + nd] = listed[j]
            nd += 1
            continue
        # both ends are in the block, so only this block writes their flags: an end already
        # gone or kept in this pass is skipped before the walk over their faces (deferred, it
        # would be skipped by _pass_apply for the same reason: the same result)
        if vdead[a] or vdead[o] or touched[a] == pass_id or touched[o] == pass_id:
            continue
        if not _inside(a, o, lo, hi, T, tdead, R, tstart, tcount):
            deferred[count[b] + nd] = listed[j]
            nd += 1
            continue
        keep, remove, px, py, pz = _placement(a, o, method, keep_boundary, color_w2, P, Q, W, C,
                                              T, tdead, R, tstart, tcount, locked, bnd, bkeep)
        if st[0] + tcount[keep] + tcount[remove] > end:
            deferred[count[b] + nd] = listed[j]
            nd += 1
            continue
        st[3] += 2
        if _collapse_turn_inline(remove, keep, px, py, pz, P, Q, W, T, N0, tdead, R, tstart,
                                 tcount, mark2, st[3], buf, buf2, mark, st[3] - 1, params,
                                 qbuf) == _REJECTED:
            continue
        if span_weight > 0.0 and ccost[i] + span_weight * _span_error(
                remove, keep, px, py, pz, P, Q, W, T, tdead, R,
                tstart, tcount, qbuf) > error_goal:
            continue
        _collapse_inline(remove, keep, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                         moved, R, tstart, tcount, st)
        touched[keep] = pass_id
        made += 1
    deferred_count[b] = nd


@njit(cache=True, error_model="numpy")
def _blocks_finish(order, state, plan):
    """After :func:`_apply_block` ran for every block: adds the blocks' counts to ``state`` and
    returns ``(made, deferred)``, the proposals left for :func:`_pass_apply` in the pass's
    order."""
    count, listed, need, quota, bstate, deferred, deferred_count, base_stamp = plan
    base = base_stamp[0]
    blocks = quota.shape[0]
    k = deferred.shape[0]
    made = 0
    for b in range(blocks):
        made += bstate[b, 4]
        state[2] += bstate[b, 2]  # faces removed (counted down from 0)
        state[4] += bstate[b, 4]
        state[3] = max(state[3], bstate[b, 3])
    state[0] = base + need[blocks] if made else state[0]
    # deferred proposals in the pass's order (a merge of the blocks' ordered lists)
    out = np.empty(k, np.int32)
    nout = 0
    for b in range(blocks):
        for j in range(deferred_count[b]):
            out[nout] = deferred[count[b] + j]
            nout += 1
    positions = np.sort(out[:nout])
    result = np.empty(nout, np.int32)
    for j in range(nout):
        result[j] = order[positions[j]]
    return made, result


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
