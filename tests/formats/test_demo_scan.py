"""The demo scan and ground truth as files: generated on demand, cached by parameters, atomic."""

import os
from pathlib import Path

import numpy as np
import pytest

from addon.core import demo
from addon.core.distance import point_distances
from addon.core.spatial_grid import build_grid
from addon.formats import demo_scan


@pytest.fixture(scope="module")
def small_scan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cache")
    return folder, demo_scan.default_scan_path(folder, n_points=40_000)


def test_generated_once_then_cached(small_scan):
    folder, path = small_scan
    assert os.path.isfile(path) and os.path.dirname(path) == str(folder)
    stamp = os.stat(path).st_mtime_ns
    assert demo_scan.default_scan_path(folder, n_points=40_000) == path
    assert os.stat(path).st_mtime_ns == stamp
    assert os.listdir(folder) == [os.path.basename(path)]          # no partial files left
    # Other parameters, other file.
    assert demo_scan._cache_name(40_000, 1, demo.DEFAULT_STATIONS, "ptx", {}) != os.path.basename(path)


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


def test_bad_arguments():
    with pytest.raises(ValueError, match="format"):
        demo_scan.default_scan_path(n_points=1000, fmt="las")
    with pytest.raises(ValueError, match="step"):
        demo_scan.default_scan_path(n_points=1000, step=0.1)


def test_default_cache_dir_is_a_user_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("SCANREEL_CACHE", str(tmp_path))
    assert demo_scan.user_cache_dir() == tmp_path
    monkeypatch.delenv("SCANREEL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert demo_scan.user_cache_dir() == tmp_path / "xdg" / "scanreel"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert demo_scan.user_cache_dir() == Path.home() / ".cache" / "scanreel"
    # never the extension's own folder (read-only once installed)
    import addon
    assert Path(addon.__file__).resolve().parents[1] not in demo_scan.user_cache_dir().resolve().parents


def test_ground_truth_ply_reads_back_as_the_theatre(tmp_path):
    path = demo_scan.ground_truth_path(tmp_path)
    assert demo_scan.ground_truth_path(tmp_path) == path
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
    assert demo_scan.main(["3000", "--cache", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    written = [p for p in tmp_path.iterdir() if p.suffix == ".ptx"]
    assert len(written) == 1 and str(written[0]) in out and "%" in out
