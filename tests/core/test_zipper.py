"""Zippering the borders between stations' pieces (addon.core.fuse.zipper)."""

import numpy as np
import pytest

from addon.core.fuse.zipper import zipper_borders
from addon.core.holes import _border_halfedges


def sheet(x0, x1, nx, y0, y1, ny, z=0.0, start=0):
    """A flat grid in the plane z, counter-clockwise seen from +z: positions, triangles."""
    xs, ys = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return P, T + start


def two_sheets(gap=0.1, step_a=0.1, step_b=0.1, dz=0.0):
    """Sheet A on x in [0, 1], sheet B from x = 1 + gap, both 1 wide in y; labels 0 and 1."""
    na = int(round(1 / step_a)) + 1
    nb = int(round(1 / step_b)) + 1
    pa, ta = sheet(0, 1, na, 0, 1, na)
    pb, tb = sheet(1 + gap, 2 + gap, nb, 0, 1, nb, z=dz, start=len(pa))
    labels = np.concatenate([np.zeros(len(pa), int), np.ones(len(pb), int)])
    return np.concatenate([pa, pb]), np.concatenate([ta, tb]), labels


def n_parts(n, triangles):
    parent = np.arange(n)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b, c in triangles:
        for u, v in ((a, b), (b, c)):
            ru, rv = find(u), find(v)
            if ru != rv:
                parent[ru] = rv
    used = np.unique(triangles)
    return len({find(v) for v in used})


def check_manifold_oriented(n, triangles):
    """No directed edge twice (consistent orientation, no third face), no duplicate faces."""
    t = np.asarray(triangles, np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    keys = directed[:, 0] * n + directed[:, 1]
    assert len(np.unique(keys)) == len(keys), "a directed edge is used twice"
    faces = np.sort(t, axis=1)
    assert len(np.unique(faces, axis=0)) == len(faces), "duplicate face"
    und = np.sort(directed, axis=1)
    _, counts = np.unique(und[:, 0] * n + und[:, 1], return_counts=True)
    assert counts.max() <= 2


def normals_z(P, T):
    a, b, c = (P[T[:, k]] for k in range(3))
    return np.cross(b - a, c - a)[:, 2]


def test_two_sheets_with_a_slit_are_stitched_into_one_oriented_part():
    P, T, labels = two_sheets(gap=0.1)
    assert n_parts(len(P), T) == 2
    T2, k = zipper_borders(P, T, labels)
    assert k == 20                                  # 10 + 10 edges along the slit, one triangle each
    assert np.array_equal(T2[:len(T)], T)
    check_manifold_oriented(len(P), T2)
    assert n_parts(len(P), T2) == 1
    assert (normals_z(P, T2) > 0).all()             # faces +z like their neighbours
    tails, _, _ = _border_halfedges(T2.astype(np.int32), len(P))
    # only the outer rim is left: 2 * (20 + 10) edges of a 2.1 x 1 rectangle (the slit's ends)
    assert len(tails) == 2 * (10 + 10) + 2 * 10 + 2
    # the slit is filled: its area is covered
    a, b, c = (P[T2[len(T):, k]] for k in range(3))
    assert np.isclose(0.5 * np.abs(normals_z(P, T2[len(T):])).sum(), 0.1 * 1.0)


def test_chains_of_unequal_density_are_stitched():
    P, T, labels = two_sheets(gap=0.08, step_a=0.05, step_b=0.1)
    T2, k = zipper_borders(P, T, labels)
    assert k == 20 + 10
    check_manifold_oriented(len(P), T2)
    assert n_parts(len(P), T2) == 1
    assert (normals_z(P, T2) > 0).all()
    assert np.isclose(0.5 * np.abs(normals_z(P, T2[len(T):])).sum(), 0.08 * 1.0)
    # no new triangle longer than the reach (2 local edge lengths of the coarse side)
    new = T2[len(T):]
    edges = np.concatenate([new[:, [0, 1]], new[:, [1, 2]], new[:, [2, 0]]])
    assert np.linalg.norm(P[edges[:, 0]] - P[edges[:, 1]], axis=1).max() <= 2 * 0.12


def test_no_stitching_across_a_depth_jump_or_beyond_the_reach():
    # B 0.5 behind A (a depth jump, five spacings)
    P, T, labels = two_sheets(gap=0.1, dz=0.5)
    T2, k = zipper_borders(P, T, labels)
    assert k == 0 and np.array_equal(T2, T)
    # a gap of four spacings: beyond twice the edge length
    P, T, labels = two_sheets(gap=0.4)
    T2, k = zipper_borders(P, T, labels)
    assert k == 0
    # the same gap with a wider reach is stitched (so the reach is what stops it)
    T3, k3 = zipper_borders(P, T, labels, factor=5.0)
    assert k3 > 0
    check_manifold_oriented(len(P), T3)


def test_overlapping_sheets_facing_away_are_not_folded_together():
    # A's rim lies over B's interior and B's rim over A's (a double layer, not a slit): the
    # matches lie behind each other's open side, so nothing is stitched
    P, T, labels = two_sheets(gap=-0.5)
    T2, k = zipper_borders(P, T, labels)
    assert k == 0


def test_same_station_borders_and_empty_input_are_unchanged():
    P, T, labels = two_sheets(gap=0.1)
    T2, k = zipper_borders(P, T, np.zeros(len(P), int))
    assert k == 0 and np.array_equal(T2, T)
    T2, k = zipper_borders(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros(0, int))
    assert k == 0 and T2.shape == (0, 3)
    # a closed surface (a tetrahedron) has no border
    P4 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    T4 = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    T2, k = zipper_borders(P4, T4, np.array([0, 1, 0, 1]))
    assert k == 0 and np.array_equal(T2, T4)
    with pytest.raises(ValueError, match="labels"):
        zipper_borders(P, T, labels[:-1])
