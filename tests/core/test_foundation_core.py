"""Containers and mesh checks of the numpy core (scanset.py, mesh.py)."""

import numpy as np
import pytest

from addon.core import mesh
from addon.core.scanset import Scan, ScanSet, concatenate, transform_points

pytestmark = pytest.mark.smoke


def test_mesh_checks():
    with pytest.raises(ValueError, match="out of range"):
        mesh.check_triangles([[0, 1, 4]], 4, "square")
    with pytest.raises(ValueError, match="NaN"):
        mesh.check_positions([[0, 0, np.nan]], "cloud")
    assert mesh.check_triangles(np.zeros((0, 3)), 0).shape == (0, 3)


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
