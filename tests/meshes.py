"""Test meshes and mesh checks shared by the tests and benchmarks (one home for each).

* :func:`grid` and :func:`torus` build the synthetic meshes (open sheet, closed surface);
* :func:`edge_use_counts`, :func:`duplicate_triangles`, :func:`triangle_normals` and
  :func:`triangle_areas` check results (the product needs none of them);
* :func:`read_ascii_ply`: ``addon.formats.ply`` reads points only (range scans); the Stanford
  bunny's reference mesh also has a face element, read here for the simplification tests and
  benchmark.

Meshes are ``positions`` (n, 3) float64 and ``triangles`` (m, 3) int32, counter-clockwise.
"""

import numpy as np


def read_ascii_ply(path):
    """Vertices (n, 3) float64 and triangles (m, 3) int32 of an ASCII PLY whose vertex rows
    start with x y z and whose faces are ``3 i j k`` (the bunny's ``bun_zipper*.ply``)."""
    with open(path, "rb") as f:
        n_vertices = n_faces = 0
        while True:
            line = f.readline().decode().strip()
            if line.startswith("element vertex"):
                n_vertices = int(line.split()[2])
            elif line.startswith("element face"):
                n_faces = int(line.split()[2])
            elif line == "end_header":
                break
        verts = np.loadtxt(f, max_rows=n_vertices)[:, :3]
        faces = np.loadtxt(f, max_rows=n_faces, dtype=np.int64)[:, 1:4]
    return verts, faces.astype(np.int32)


def grid(k, height=None, lo=0.0, hi=1.0):
    """k x k vertices on [lo, hi]^2, two triangles per cell, counter-clockwise from +Z.

    ::

        c---d      vertex (row i, column j) is i * k + j at x = column, y = row;
        | / |      cell (a, b, c, d): triangles (a, b, d) and (a, d, c), all the (a, b, d)
        a---b      first (cell order), then all the (a, d, c)

    ``height(x, y)`` gives z (default flat). Returns positions (k*k, 3), triangles
    (2 (k-1)^2, 3) int32.
    """
    x, y = np.meshgrid(np.linspace(lo, hi, k), np.linspace(lo, hi, k), indexing="xy")
    z = np.zeros_like(x) if height is None else height(x, y)
    positions = np.c_[x.ravel(), y.ravel(), z.ravel()]
    idx = np.arange(k * k).reshape(k, k)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.r_[np.c_[a, b, d], np.c_[a, d, c]].astype(np.int32)
    return positions, triangles


def torus(nu=48, nv=24, R=1.0, r=0.35, minor=None):
    """Closed torus of nu x nv vertices about z: major radius R, minor radius r, or
    ``minor(U, V)`` for a bumpy one (U, V: (nu, nv) angles). Vertex (i, j) is i * nv + j;
    quad (i, j) gives triangles (a, b, c) then, after all of those, (a, c, d)."""
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    rr = r if minor is None else minor(U, V)
    P = np.c_[((R + rr * np.cos(V)) * np.cos(U)).ravel(),
              ((R + rr * np.cos(V)) * np.sin(U)).ravel(),
              (rr * np.sin(V)).ravel()]
    i, j = np.arange(nu)[:, None], np.arange(nv)[None, :]
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    T = np.r_[np.c_[a.ravel(), b.ravel(), c.ravel()], np.c_[a.ravel(), c.ravel(), d.ravel()]]
    return P, T.astype(np.int32)


def triangle_normals(positions, triangles):
    """Unnormalised normals (twice the area vector), (m, 3) float64."""
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def triangle_areas(positions, triangles):
    """Area of every triangle, (m,) float64."""
    return 0.5 * np.linalg.norm(triangle_normals(positions, triangles), axis=1)


def edge_use_counts(triangles):
    """Undirected edges (k, 2) int32 (``a < b``, sorted) and how many triangles use each, (k,)
    int64: 1 is a boundary edge, 2 manifold interior, more non-manifold."""
    triangles = np.asarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.zeros((0, 2), np.int32), np.zeros(0, np.int64)
    pairs = np.stack([triangles, triangles[:, [1, 2, 0]]], axis=-1).reshape(-1, 2)
    pairs.sort(axis=1)
    edges, counts = np.unique(pairs, axis=0, return_counts=True)
    return edges.astype(np.int32), counts


def duplicate_triangles(triangles):
    """(m,) bool: True for every triangle whose vertex set already appeared earlier."""
    if len(triangles) == 0:
        return np.zeros(0, bool)
    key = np.sort(triangles, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    dup = np.ones(len(triangles), bool)
    dup[first] = False
    return dup
