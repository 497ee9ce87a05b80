"""The random method's loop (the seed paper's): vertices in random order, each collapsed into a
random neighbour that passes the checks."""

from __future__ import annotations

from ..quadric import borrow, njit
from .checks import _collapse_turn, _roles
from .collapse import _collapse
from .options import REJECTED as _REJECTED
from .topology import _borrowed, _borrowed_scratch, _ring, _shared


@njit(cache=True, error_model="numpy")
def _random_steps(order, picks, pos, budget, target, opts, geom, flags, refs, state, scratch):
    """The seed paper's loop: for vertices ``order[pos:pos + budget]``, collapse each into a
    random neighbour (``picks`` (n,) float64 in [0, 1) chooses where to start in its ring),
    stopping at ``target`` live faces. Returns ``(R, new pos)``."""
    method, keep_boundary, params = opts
    Rown = refs[0]  # reallocated by _collapse and returned: never borrowed
    geom, flags, refs = _borrowed(geom, flags, refs)
    P, Q, W, C, T, N0 = geom
    tdead, vdead, version, moved, bnd, locked = flags
    R, tstart, tcount = refs
    mark, mark2, buf, buf2, buf3, qbuf, pbuf = _borrowed_scratch(scratch)
    order, picks, params, state = borrow(order), borrow(picks), borrow(params), borrow(state)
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
            role = _roles(u, v, shared, locked, bnd, keep_boundary)
            if role != 1 and role != 2:
                continue
            state[3] += 2
            px, py, pz = P[v, 0], P[v, 1], P[v, 2]
            # u's ring stays in buf while the checks use buf2 and buf3
            if _collapse_turn(u, v, px, py, pz, P, Q, W, T, N0, tdead, R, tstart, tcount, mark2,
                              state[3], buf2, buf3, mark, state[3] - 1, params,
                              qbuf) != _REJECTED:
                Rown = _collapse(u, v, px, py, pz, P, Q, W, T, tdead, vdead, version, bnd,
                              moved, Rown, tstart, tcount, state)
                R = borrow(Rown)
                break
    return Rown, i
