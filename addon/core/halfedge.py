"""Half-edge helpers over flat triangle arrays (delaunator layout).

Half-edge ``e`` belongs to triangle ``e // 3`` and runs from corner ``triangles.flat[e]`` to
the next corner of the same triangle::

        c
       / \\         e = 3t + 0 : a -> b
      /   \\        e = 3t + 1 : b -> c
     a --- b       e = 3t + 2 : c -> a

``halfedges[e]`` is the twin (the same edge seen from the neighbouring triangle) or -1 on
the boundary.
"""

from __future__ import annotations

import numpy as np


def next_halfedge(e):
    """Next half-edge inside the same triangle (works on ints and int arrays)."""
    return e - e % 3 + (e + 1) % 3


def prev_halfedge(e):
    """Previous half-edge inside the same triangle (works on ints and int arrays)."""
    return e - e % 3 + (e + 2) % 3


def build_halfedges(triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """Twin of every half-edge.

    Parameters
    ----------
    triangles : (m, 3) int
        Vertex indices, counter-clockwise.
    n_vertices : int
        Number of vertices (upper bound of the indices).

    Returns
    -------
    halfedges : (3m,) int32
        Twin half-edge index, or -1 on the boundary. On a non-manifold edge (used more
        than twice) one of the opposite half-edges is picked; check with
        :func:`addon.core.mesh.edge_use_counts` first when it matters.
    """
    triangles = np.asarray(triangles)
    if len(triangles) == 0:
        return np.zeros(0, np.int32)
    tails = triangles.ravel().astype(np.int64)
    heads = triangles[:, [1, 2, 0]].ravel().astype(np.int64)
    keys = tails * n_vertices + heads        # directed edge tail -> head
    twins = heads * n_vertices + tails       # key the twin would have
    order = np.argsort(keys, kind="stable")
    pos = np.minimum(np.searchsorted(keys, twins, sorter=order), len(keys) - 1)
    found = keys[order[pos]] == twins
    halfedges = np.full(len(keys), -1, np.int32)
    halfedges[found] = order[pos[found]]
    return halfedges


def vertex_adjacency(edges: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR vertex adjacency from undirected edges.

    Parameters
    ----------
    edges : (k, 2) int
        Undirected edges, each listed once.
    n_vertices : int

    Returns
    -------
    offsets : (n_vertices + 1,) int64
    neighbors : (2k,) int32
        Neighbours of ``v`` are ``neighbors[offsets[v]:offsets[v + 1]]``, sorted.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    both = np.concatenate([edges, edges[:, ::-1]])
    order = np.lexsort((both[:, 1], both[:, 0]))
    both = both[order]
    counts = np.bincount(both[:, 0], minlength=n_vertices)
    offsets = np.zeros(n_vertices + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    return offsets, both[:, 1].astype(np.int32)


def unique_edges(triangles: np.ndarray) -> np.ndarray:
    """Undirected edges of a triangle list, each once, as (k, 2) int32 with ``a < b``."""
    triangles = np.asarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.zeros((0, 2), np.int32)
    pairs = np.stack([triangles, triangles[:, [1, 2, 0]]], axis=-1).reshape(-1, 2)
    pairs.sort(axis=1)
    return np.unique(pairs, axis=0).astype(np.int32)
