"""The default demo scan: generated on demand, cached by parameters, two stations with markers."""

import os

import numpy as np
import pytest

from addon.core import demo
from addon.core.distance import point_distances
from addon.core.scanner import find_markers
from addon.core.spatial_grid import build_grid


@pytest.fixture(scope="module")
def small_scan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cache")
    return folder, demo.default_scan_path(folder, n_points=40_000)


def test_generated_once_then_cached(small_scan):
    folder, path = small_scan
    assert os.path.isfile(path) and os.path.dirname(path) == str(folder)
    stamp = os.stat(path).st_mtime_ns
    assert demo.default_scan_path(folder, n_points=40_000) == path
    assert os.stat(path).st_mtime_ns == stamp
    assert not [p for p in os.listdir(folder) if p.endswith(".part")]
    # Other parameters, other file.
    assert demo._cache_name(40_000, 1, demo.DEFAULT_STATIONS, "ptx", {}) != os.path.basename(path)


def test_file_reads_back_with_the_default_stations(small_scan):
    from addon.formats import read

    scan_set = read(small_scan[1])
    assert len(scan_set.scans) == len(demo.DEFAULT_STATIONS) == 2
    assert 0.95 * 40_000 < scan_set.n_points <= 40_000
    for station, scan in zip(demo.DEFAULT_STATIONS, scan_set.scans):
        np.testing.assert_allclose(scan.pose, station.pose(), atol=1e-9)
        assert not np.allclose(scan.pose[:3, :3], np.eye(3))     # registration is not trivial
    # Every point is within the noise of the ground truth.
    truth = demo.ground_truth()
    d = point_distances(scan_set.positions, grid=build_grid(truth.positions, truth.triangles))
    assert np.percentile(d, 99) < 0.06


def test_default_demo_sees_every_marker_from_both_stations():
    sim = demo.simulate_demo(300_000, elevation_range=(-20.0, 30.0))   # the default step, a band
    for scan in sim.scan_set.scans:
        s = scan.slice
        centres, _ = find_markers(sim.scan_set.positions[s], sim.scan_set.intensity[s], demo.MARKER_RADIUS)
        distance = np.linalg.norm(centres[:, None] - demo.MARKER_CENTRES[None], axis=2)
        assert len(centres) == len(demo.MARKER_CENTRES)
        assert distance.min(1).max() < 0.05


def test_bad_arguments():
    with pytest.raises(ValueError, match="format"):
        demo.default_scan_path(n_points=1000, fmt="las")
    with pytest.raises(ValueError, match="step"):
        demo.default_scan_path(n_points=1000, step=0.1)
    with pytest.raises(ValueError, match="at least"):
        demo.demo_settings(3)


def test_default_cache_dir_honours_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SCANREEL_CACHE", str(tmp_path))
    assert demo.default_cache_dir() == tmp_path
    monkeypatch.delenv("SCANREEL_CACHE")
    assert demo.default_cache_dir() == demo.REPO_ROOT / "out" / "cache"


def test_documented_free_air_is_clear_of_the_theatre():
    """The camera-path regions promised in addon.core.theatre's docstring hold no geometry."""
    rng = np.random.default_rng(0)
    aisle = np.c_[rng.uniform(-0.6, 0.6, 3000), rng.uniform(9.0, 24.0, 3000), rng.uniform(0.3, 3.5, 3000)]
    above = np.c_[rng.uniform(-5.5, 5.5, 3000), rng.uniform(9.0, 18.5, 3000), rng.uniform(1.2, 8.8, 3000)]
    site = demo.ground_truth()
    for points in (aisle, above):
        assert demo.clearance(points, site).min() > 0.05
    # And the stations themselves stand in free air.
    origins = np.array([s.origin for s in demo.DEFAULT_STATIONS])
    assert demo.clearance(origins, site).min() > 0.5


def test_score_mesh_of_the_truth_and_of_a_shifted_copy():
    site = demo.ground_truth()
    assert demo.score_mesh(site.positions, site.triangles, site=site).max_mm < 1e-6
    # Offsets are added back: a copy stored 5 m off with its offset scores exactly zero too.
    shifted = site.positions - [5.0, 0.0, 0.0]
    assert demo.score_mesh(shifted, site.triangles, offset=(5.0, 0.0, 0.0), site=site).max_mm < 1e-6
    # Raising everything 10 mm: horizontal surfaces are 10 mm off, walls 0, nothing more than 10.
    report = demo.score_mesh(site.positions + [0, 0, 0.01], site.triangles, site=site)
    assert 1.0 < report.mean_mm < 10.0 and report.max_mm <= 10.0 + 1e-6


def test_ground_truth_ply_reads_back_as_the_theatre(tmp_path):
    path = demo.ground_truth_path(tmp_path)
    assert demo.ground_truth_path(tmp_path) == path
    site = demo.ground_truth()
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    assert f"element vertex {len(site.positions)}" in header
    assert f"element face {site.n_triangles}" in header
    vertex = np.dtype([("p", "<f4", (3,)), ("rgb", "u1", (3,))])
    face = np.dtype([("n", "u1"), ("v", "<i4", (3,)), ("m", "u1")])
    vertices = np.frombuffer(data, vertex, len(site.positions), end)
    faces = np.frombuffer(data, face, site.n_triangles, end + vertex.itemsize * len(site.positions))
    np.testing.assert_allclose(vertices["p"], site.positions, atol=1e-5)
    np.testing.assert_array_equal(faces["v"], site.triangles)
    np.testing.assert_array_equal(faces["m"], site.material_ids)
    np.testing.assert_array_equal(vertices["rgb"][site.triangles[:, 0]], site.colors())
    assert len(data) == end + vertex.itemsize * len(site.positions) + face.itemsize * site.n_triangles


def test_command_line_prints_the_path(tmp_path, capsys):
    assert demo.main(["3000", "--cache", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    written = [p for p in tmp_path.iterdir() if p.suffix == ".ptx"]
    assert len(written) == 1 and str(written[0]) in out and "%" in out
