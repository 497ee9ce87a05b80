"""Containers and mesh helpers of the numpy core (scanset.py, halfedge.py, mesh.py)."""

import numpy as np
import pytest

from addon.core import halfedge, mesh
from addon.core.scanset import Scan, ScanSet, concatenate, transform_points

pytestmark = pytest.mark.smoke

#   3 ------ 2
#   |  t1  / |      two counter-clockwise triangles sharing the diagonal 0-2:
#   |    /   |      t0 = (0, 1, 2), t1 = (0, 2, 3)
#   |  /  t0 |
#   0 ------ 1
SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
SQUARE_TRIS = np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def test_halfedges_pair_the_shared_diagonal():
    he = halfedge.build_halfedges(SQUARE_TRIS, 4)
    # t0: 0->1 (e0), 1->2 (e1), 2->0 (e2); t1: 0->2 (e3), 2->3 (e4), 3->0 (e5); e2 and e3 are twins
    assert he.tolist() == [-1, -1, 3, 2, -1, -1]
    e = np.arange(6)
    assert (halfedge.next_halfedge(halfedge.prev_halfedge(e)) == e).all()
    assert halfedge.next_halfedge(2) == 0 and halfedge.prev_halfedge(3) == 5


def test_halfedge_twins_are_involutive_on_a_grid():
    n = 6
    v = np.arange(n * n).reshape(n, n)
    a, b, c, d = v[:-1, :-1].ravel(), v[1:, :-1].ravel(), v[1:, 1:].ravel(), v[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    he = halfedge.build_halfedges(tris, n * n)
    inner = he >= 0
    assert (he[he[inner]] == np.flatnonzero(inner)).all()
    assert (~inner).sum() == 4 * (n - 1)  # boundary half-edges


def test_vertex_adjacency_csr():
    edges = halfedge.unique_edges(SQUARE_TRIS)
    assert edges.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]
    offsets, neighbors = halfedge.vertex_adjacency(edges, 4)
    assert neighbors[offsets[0]:offsets[1]].tolist() == [1, 2, 3]
    assert neighbors[offsets[1]:offsets[2]].tolist() == [0, 2]


def test_edge_use_counts_and_checks():
    edges, counts = mesh.edge_use_counts(SQUARE_TRIS)
    assert dict(zip(map(tuple, edges.tolist()), counts.tolist()))[(0, 2)] == 2
    with pytest.raises(ValueError, match="out of range"):
        mesh.check_triangles([[0, 1, 4]], 4, "square")
    with pytest.raises(ValueError, match="NaN"):
        mesh.check_positions([[0, 0, np.nan]], "cloud")
    assert mesh.check_triangles(np.zeros((0, 3)), 0).shape == (0, 3)


def test_degenerate_duplicate_compact_and_fans():
    tris = np.array([[0, 1, 2], [0, 2, 2], [2, 1, 0], [0, 2, 3]], np.int32)
    assert mesh.is_degenerate(SQUARE, tris).tolist() == [False, True, False, False]
    assert mesh.duplicate_triangles(tris).tolist() == [False, False, True, False]
    positions, compacted, birth = mesh.compact(np.vstack([SQUARE, [[9, 9, 9]]]), SQUARE_TRIS)
    assert birth.tolist() == [0, 1, 2, 3] and len(positions) == 4
    np.testing.assert_array_equal(compacted, SQUARE_TRIS)
    fans = mesh.fan_triangulate([4, 3], [0, 1, 2, 3, 4, 5, 6])
    assert fans.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6]]
    with pytest.raises(ValueError):
        mesh.fan_triangulate([2], [0, 1])
    np.testing.assert_allclose(mesh.triangle_areas(SQUARE, SQUARE_TRIS), [0.5, 0.5])


def make_scan_set(n1=3, n2=2):
    pose = np.eye(4)
    pose[:3, 3] = (10, 0, 0)
    return ScanSet(
        positions=np.arange((n1 + n2) * 3, dtype=float).reshape(-1, 3),
        colors=np.zeros((n1 + n2, 3), np.uint8),
        intensity=np.linspace(0, 1, n1 + n2).astype(np.float32),
        scans=[Scan("a", np.eye(4), np.zeros(3), 0, n1, (1, n1), np.arange(n1)),
               Scan("b", pose, pose[:3, 3], n1, n1 + n2)],
        source="test")


def test_scan_set_subset_keeps_station_slices():
    s = make_scan_set()
    s.validate()
    sub = s.subset(np.array([True, False, True, False, True]))
    sub.validate()
    assert [(sc.start, sc.stop) for sc in sub.scans] == [(0, 2), (2, 3)]
    assert sub.scans[0].grid_index.tolist() == [0, 2]
    np.testing.assert_array_equal(sub.positions, s.positions[[0, 2, 4]])


def test_scan_set_validate_catches_gaps_and_lengths():
    s = make_scan_set()
    s.scans[1].start = 4
    with pytest.raises(ValueError, match="does not follow"):
        s.validate()
    s = make_scan_set()
    s.intensity = s.intensity[:2]
    with pytest.raises(ValueError, match="intensity has 2 rows"):
        s.validate()


def test_concatenate_offsets_stations_and_drops_partial_attributes():
    a, b = make_scan_set(), make_scan_set(2, 2)
    b.colors = None
    joined = concatenate([a, b])
    joined.validate()
    assert joined.n_points == 9 and joined.colors is None and joined.intensity is not None
    assert [sc.start for sc in joined.scans] == [0, 3, 5, 7]


def test_transform_points_uses_column_vectors():
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # +90 degrees about z
    pose[:3, 3] = (1, 2, 3)
    np.testing.assert_allclose(transform_points(pose, np.array([[1.0, 0, 0]])), [[1, 3, 3]])
