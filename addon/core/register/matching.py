"""Label-free correspondence of two stations' targets from their mutual distances."""

from __future__ import annotations

import numpy as np

from ..scanset import transform_points
from .rigid import fit_rigid


# --------------------------------------------------------------------------------------------
# 2. Correspondence from mutual distances


def match_markers(a, b, tolerance, max_nodes: int = 2000) -> np.ndarray:
    """Pair two stations' targets without labels, from their mutual distances.

    Candidate pairs ``(i, p)`` are the nodes of a graph; ``(i, p)`` and ``(j, q)`` are joined when
    ``i != j``, ``p != q`` and ``| |a_i - a_j| - |b_p - b_q| | <= tol`` (a rigid motion keeps every
    distance). The largest clique is the largest set of targets consistent with one rigid
    motion. A missing target is simply absent from it, a spurious one fits no distances. Among
    equally large cliques the one with the smallest rigid-fit residual wins.

    Parameters
    ----------
    a : (ka, 3) float, b : (kb, 3) float
        Target centres of the two stations (each in its own frame).
    tolerance : float or (ka, kb, ka, kb)-broadcastable array
        Allowed difference of distances, metres (a scalar, or per pair of candidates).
    max_nodes : int
        Guard on ``ka * kb``.

    Returns
    -------
    (m, 2) int64
        Rows ``(i, p)``: target ``a[i]`` is ``b[p]``. Empty (0, 2) when fewer than 2 agree.
    """
    a = np.asarray(a, np.float64).reshape(-1, 3)
    b = np.asarray(b, np.float64).reshape(-1, 3)
    ka, kb = len(a), len(b)
    if ka < 2 or kb < 2:
        return np.zeros((0, 2), np.int64)
    if ka * kb > max_nodes:
        raise ValueError(f"too many targets to match ({ka} x {kb}); raise the intensity threshold")
    da = np.linalg.norm(a[:, None] - a[None], axis=2)            # (ka, ka)
    db = np.linalg.norm(b[:, None] - b[None], axis=2)            # (kb, kb)
    # compatible[i, p, j, q]: a_i<->b_p and a_j<->b_q agree on the distance.
    diff = np.abs(da[:, None, :, None] - db[None, :, None, :])
    compatible = diff <= tolerance
    eye_a = np.eye(ka, dtype=bool)[:, None, :, None]
    eye_b = np.eye(kb, dtype=bool)[None, :, None, :]
    compatible &= ~eye_a & ~eye_b
    adjacency = compatible.reshape(ka * kb, ka * kb)
    neighbours = [set(np.flatnonzero(row).tolist()) for row in adjacency]
    cliques = _maximum_cliques(neighbours)
    if not cliques or len(cliques[0]) < 2:
        return np.zeros((0, 2), np.int64)
    best, best_rms = None, np.inf
    for clique in cliques:
        pairs = np.array(sorted((n // kb, n % kb) for n in clique), np.int64)
        if len(pairs) >= 3:
            pose = fit_rigid(b[pairs[:, 1]], a[pairs[:, 0]])
            rms = float(np.sqrt(np.mean(np.sum((transform_points(pose, b[pairs[:, 1]])
                                                - a[pairs[:, 0]]) ** 2, axis=1))))
        else:
            rms = float(diff[pairs[0, 0], pairs[0, 1], pairs[1, 0], pairs[1, 1]])
        if rms < best_rms:
            best, best_rms = pairs, rms
    return best


def _maximum_cliques(neighbours) -> list:
    """All cliques of the largest size (Bron-Kerbosch with pivoting over sets of node ids)."""
    found = []
    best = [0]

    def expand(r, p, x):
        if not p and not x:
            if len(r) > best[0]:
                best[0] = len(r)
                found.clear()
            if len(r) == best[0]:
                found.append(sorted(r))
            return
        if len(r) + len(p) < best[0]:
            return                                       # cannot beat the best clique
        pivot = max(p | x, key=lambda u: len(neighbours[u] & p))
        for v in list(p - neighbours[pivot]):
            expand(r | {v}, p & neighbours[v], x & neighbours[v])
            p = p - {v}
            x = x | {v}

    nodes = {v for v, n in enumerate(neighbours) if n}
    expand(set(), nodes, set())
    return found
