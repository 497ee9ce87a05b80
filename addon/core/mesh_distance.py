"""Distances between two triangle meshes: symmetric Hausdorff and RMS by surface sampling.

Both meshes are ``positions`` (n, 3) float64 plus ``triangles`` (m, 3) int. Points are sampled
on one surface (its vertices plus area-weighted random points) and their exact distance to the
other surface is found with a uniform grid of triangle bounding boxes searched in growing
shells, so no KD-tree (and no scipy, which Blender lacks) is needed. This is what Metro
(Cignoni, Rocchini, Scopigno 1998) measures; the point-to-triangle distance follows Eberly,
"Distance between point and triangle in 3D" (region tests on the barycentric plane).
"""

from __future__ import annotations

import numpy as np

from .quadric import njit


@njit(cache=True)
def _point_triangle_d2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        qx, qy, qz = ax + v * abx - px, ay + v * aby - py, az + v * abz - pz
        return qx * qx + qy * qy + qz * qz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        qx, qy, qz = ax + w * acx - px, ay + w * acy - py, az + w * acz - pz
        return qx * qx + qy * qy + qz * qz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        qx = bx + w * (cx - bx) - px
        qy = by + w * (cy - by) - py
        qz = bz + w * (cz - bz) - pz
        return qx * qx + qy * qy + qz * qz
    denom = va + vb + vc
    if denom == 0.0:  # zero-area triangle not caught above: nearest corner is close enough
        return min(apx * apx + apy * apy + apz * apz, bpx * bpx + bpy * bpy + bpz * bpz,
                   cpx * cpx + cpy * cpy + cpz * cpz)
    v = vb / denom
    w = vc / denom
    qx = ax + abx * v + acx * w - px
    qy = ay + aby * v + acy * w - py
    qz = az + abz * v + acz * w - pz
    return qx * qx + qy * qy + qz * qz


@njit(cache=True)
def _build_grid(P, T, lo, cell, dims):
    """Bucket every triangle into the cells its bounding box overlaps (CSR: start, items)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    counts = np.zeros(nx * ny * nz + 1, np.int64)
    m = T.shape[0]
    box = np.empty((m, 6), np.int64)
    for t in range(m):
        for ax in range(3):
            a = P[T[t, 0], ax]
            b = P[T[t, 1], ax]
            c = P[T[t, 2], ax]
            mn = min(a, min(b, c))
            mx = max(a, max(b, c))
            hi = dims[ax] - 1
            box[t, ax] = min(hi, max(0, int((mn - lo[ax]) / cell)))
            box[t, 3 + ax] = min(hi, max(0, int((mx - lo[ax]) / cell)))
        for i in range(box[t, 0], box[t, 3] + 1):
            for j in range(box[t, 1], box[t, 4] + 1):
                for k in range(box[t, 2], box[t, 5] + 1):
                    counts[(i * ny + j) * nz + k + 1] += 1
    for c in range(1, counts.shape[0]):
        counts[c] += counts[c - 1]
    items = np.empty(counts[-1], np.int64)
    fill = counts[:-1].copy()
    for t in range(m):
        for i in range(box[t, 0], box[t, 3] + 1):
            for j in range(box[t, 1], box[t, 4] + 1):
                for k in range(box[t, 2], box[t, 5] + 1):
                    c = (i * ny + j) * nz + k
                    items[fill[c]] = t
                    fill[c] += 1
    return counts, items


@njit(cache=True)
def _query(Q, P, T, lo, cell, dims, start, items, out):
    """Squared distance from every query point to the nearest triangle, into ``out``."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    seen = np.full(T.shape[0], -1, np.int64)
    for q in range(Q.shape[0]):
        px, py, pz = Q[q, 0], Q[q, 1], Q[q, 2]
        ci = min(nx - 1, max(0, int((px - lo[0]) / cell)))
        cj = min(ny - 1, max(0, int((py - lo[1]) / cell)))
        ck = min(nz - 1, max(0, int((pz - lo[2]) / cell)))
        best = np.inf
        ring = 0
        while True:
            # every cell in shell `ring` (Chebyshev distance) around the point's cell
            for i in range(max(0, ci - ring), min(nx, ci + ring + 1)):
                for j in range(max(0, cj - ring), min(ny, cj + ring + 1)):
                    for k in range(max(0, ck - ring), min(nz, ck + ring + 1)):
                        if max(abs(i - ci), max(abs(j - cj), abs(k - ck))) != ring:
                            continue
                        c = (i * ny + j) * nz + k
                        for s in range(start[c], start[c + 1]):
                            t = items[s]
                            if seen[t] == q:
                                continue
                            seen[t] = q
                            a, b, d = T[t, 0], T[t, 1], T[t, 2]
                            d2 = _point_triangle_d2(px, py, pz, P[a, 0], P[a, 1], P[a, 2],
                                                    P[b, 0], P[b, 1], P[b, 2],
                                                    P[d, 0], P[d, 1], P[d, 2])
                            if d2 < best:
                                best = d2
            # cells beyond this shell are at least `ring * cell` away from the point
            reach = ring * cell
            if best <= reach * reach:
                break
            if ring > nx and ring > ny and ring > nz:
                break
            ring += 1
        out[q] = best


def point_mesh_distance(points, positions, triangles) -> np.ndarray:
    """Distance from each point to the nearest point of a triangle mesh.

    Parameters
    ----------
    points : (k, 3) float64
    positions : (n, 3) float64
    triangles : (m, 3) int, m >= 1

    Returns
    -------
    (k,) float64 distances.
    """
    P = np.ascontiguousarray(positions, dtype=np.float64)
    T = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
    Qp = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(T) == 0:
        raise ValueError("point_mesh_distance: the mesh has no triangles")
    used = P[np.unique(T)]
    lo = np.minimum(used.min(axis=0), Qp.min(axis=0) if len(Qp) else used.min(axis=0))
    hi = np.maximum(used.max(axis=0), Qp.max(axis=0) if len(Qp) else used.max(axis=0))
    extent = float((hi - lo).max()) or 1.0
    # about two triangles per cell on a surface: cell ~ 1.5 x the mean edge length
    edges = np.linalg.norm(P[T[:, 1]] - P[T[:, 0]], axis=1)
    cell = max(float(edges.mean()) * 1.5, extent / 512.0, 1e-12)
    dims = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64) + 1)
    while int(np.prod(dims)) > 64_000_000:  # keep the cell table bounded on thin, long meshes
        cell *= 2.0
        dims = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64) + 1)
    start, items = _build_grid(P, T, lo, cell, dims)
    out = np.empty(len(Qp))
    _query(Qp, P, T, lo, cell, dims, start, items, out)
    return np.sqrt(out)


def sample_surface(positions, triangles, n_samples: int, seed: int = 0) -> np.ndarray:
    """The used vertices plus ``n_samples`` area-weighted uniform points on the triangles,
    (n_used + n_samples, 3) float64."""
    P = np.asarray(positions, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = areas.sum()
    if n_samples <= 0 or total <= 0:
        return P[np.unique(T)]
    tri = rng.choice(len(T), size=n_samples, p=areas / total)
    r1 = np.sqrt(rng.random(n_samples))[:, None]
    r2 = rng.random(n_samples)[:, None]
    pts = (1 - r1) * a[tri] + r1 * (1 - r2) * b[tri] + r1 * r2 * c[tri]
    return np.concatenate([P[np.unique(T)], pts])


def mesh_distance(positions_a, triangles_a, positions_b, triangles_b, *, n_samples=200_000,
                  seed=0, relative=True) -> dict:
    """Symmetric Hausdorff and RMS distance between two meshes (Metro-style sampling).

    Parameters
    ----------
    positions_a, positions_b : (n, 3) float64
    triangles_a, triangles_b : (m, 3) int, each non-empty
    n_samples : int
        Random points per surface, on top of its vertices.
    seed : int
    relative : bool
        Divide by the bounding-box diagonal of mesh A (the reference), as Metro reports.

    Returns
    -------
    dict with ``hausdorff`` (max over both directions), ``rms`` (root mean square over the
    samples of both directions together), ``rms_ab``, ``rms_ba``, ``mean`` and ``diagonal``.
    """
    for name, P, T in (("a", positions_a, triangles_a), ("b", positions_b, triangles_b)):
        if len(np.asarray(T).reshape(-1, 3)) == 0:
            raise ValueError(f"mesh_distance: mesh {name} has no triangles")
    sa = sample_surface(positions_a, triangles_a, n_samples, seed)
    sb = sample_surface(positions_b, triangles_b, n_samples, seed + 1)
    d_ab = point_mesh_distance(sa, positions_b, triangles_b)
    d_ba = point_mesh_distance(sb, positions_a, triangles_a)
    used = np.asarray(positions_a)[np.unique(np.asarray(triangles_a))]
    diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    scale = diagonal if (relative and diagonal > 0) else 1.0
    both = np.concatenate([d_ab, d_ba])
    return {
        "hausdorff": float(both.max()) / scale,
        "rms": float(np.sqrt(np.mean(both ** 2))) / scale,
        "rms_ab": float(np.sqrt(np.mean(d_ab ** 2))) / scale,
        "rms_ba": float(np.sqrt(np.mean(d_ba ** 2))) / scale,
        "mean": float(both.mean()) / scale,
        "diagonal": diagonal,
    }
