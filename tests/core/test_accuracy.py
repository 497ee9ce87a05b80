"""Distances from a reconstruction to the ground truth: exact on known cases, checked by brute force."""

import numpy as np
import pytest

from addon.core.accuracy import AccuracyReport, mesh_accuracy, summarize
from addon.core.distance import point_distances, sample_triangles
from addon.core.spatial_grid import build_grid
from tests.meshes import grid


def plane(size=4.0, n=8, z=0.0):
    """An n x n quad grid of side ``size`` at height z, centred on the origin, as triangles."""
    return grid(n + 1, lambda x, y: np.full_like(x, z), lo=-size / 2, hi=size / 2)


def brute_force_distance(points, positions, triangles):
    """Point-to-triangle distance by an independent method: projection if inside, else edges."""
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    out = np.empty(len(points))
    for i, p in enumerate(points):
        h = np.einsum("ij,ij->i", p - a, n)
        proj = p - h[:, None] * n
        # Inside test with barycentric signs.
        s1 = np.einsum("ij,ij->i", np.cross(b - a, proj - a), n)
        s2 = np.einsum("ij,ij->i", np.cross(c - b, proj - b), n)
        s3 = np.einsum("ij,ij->i", np.cross(a - c, proj - c), n)
        inside = (s1 >= 0) & (s2 >= 0) & (s3 >= 0)
        best = np.where(inside, np.abs(h), np.inf)
        for q0, q1 in ((a, b), (b, c), (c, a)):
            e = q1 - q0
            t = np.clip(np.einsum("ij,ij->i", p - q0, e) / np.einsum("ij,ij->i", e, e), 0, 1)
            best = np.minimum(best, np.linalg.norm(p - (q0 + t[:, None] * e), axis=1))
        out[i] = best.min()
    return out


def test_plane_offset_by_d_gives_d_everywhere():
    truth = plane(size=10.0, n=10)
    recon = plane(size=6.0, n=5, z=0.0125)                 # inside the truth's footprint
    report = mesh_accuracy(*recon, *truth)
    assert isinstance(report, AccuracyReport)
    for value in (report.mean_mm, report.rms_mm, report.p95_mm, report.max_mm):
        assert value == pytest.approx(12.5, abs=1e-9)
    assert report.n_samples == 36 + 36                     # vertices + as many surface samples


def test_mesh_against_itself_is_zero():
    truth = plane()
    report = mesh_accuracy(*truth, *truth, n_surface_samples=500)
    assert report.max_mm < 1e-9


def test_distances_match_brute_force_in_every_voronoi_region():
    rng = np.random.default_rng(1)
    positions = rng.uniform(-1, 1, size=(60, 3))
    triangles = np.array([rng.choice(60, 3, replace=False) for _ in range(80)])
    # Near the mesh (faces), far from it (corners and edges), and outside the grid box.
    points = np.concatenate([rng.uniform(-1.2, 1.2, size=(300, 3)), rng.uniform(-4, 4, size=(100, 3))])
    got = point_distances(points, positions, triangles)
    np.testing.assert_allclose(got, brute_force_distance(points, positions, triangles), atol=1e-12)


def test_known_regions_of_one_triangle():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    triangles = np.array([[0, 1, 2]])
    points = np.array([[0.2, 0.2, 0.5],       # above the face
                       [-1.0, -1.0, 0.0],     # corner a
                       [0.5, -2.0, 0.0],      # edge ab
                       [1.0, 1.0, 0.0],       # edge bc
                       [3.0, 0.0, 4.0]])      # corner b
    expected = [0.5, np.sqrt(2), 2.0, np.sqrt(0.5), np.hypot(2, 4)]
    np.testing.assert_allclose(point_distances(points, positions, triangles), expected, atol=1e-12)


def test_grid_can_be_reused():
    truth = plane()
    grid = build_grid(*truth)
    points = np.array([[0.0, 0.0, 0.3], [1.0, 1.0, -0.2]])
    np.testing.assert_allclose(point_distances(points, grid=grid), [0.3, 0.2])


def test_summary_statistics():
    report = summarize(np.array([0.001, 0.002, 0.003, 0.004]))
    assert report.mean_mm == pytest.approx(2.5)
    assert report.rms_mm == pytest.approx(np.sqrt(7.5))
    assert report.p95_mm == pytest.approx(3.85)
    assert report.max_mm == pytest.approx(4.0)
    assert "RMS" in str(report)


def test_surface_samples_lie_on_the_mesh_and_follow_area():
    positions, triangles = plane(size=2.0, n=2)
    samples = sample_triangles(positions, triangles, 4000, np.random.default_rng(0))
    assert np.abs(samples[:, 2]).max() == 0
    assert np.abs(samples[:, :2]).max() <= 1.0
    assert np.mean(samples[:, 0] > 0) == pytest.approx(0.5, abs=0.03)


def test_bad_input_is_rejected():
    truth = plane()
    with pytest.raises(ValueError, match="NaN"):
        point_distances(np.array([[np.nan, 0, 0]]), *truth)
    with pytest.raises(ValueError, match="outside"):
        mesh_accuracy(truth[0], truth[1] + 1000, *truth)
    with pytest.raises(ValueError, match="no sample points"):
        summarize(np.array([]))
    with pytest.raises(ValueError, match="reference mesh"):
        point_distances(np.zeros((1, 3)))
