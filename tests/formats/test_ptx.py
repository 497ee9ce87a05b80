"""PTX reader and writer: hand-written fixtures, round trips, real files."""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet, transform_points
from addon.formats import ScanFormatError, read
from addon.formats.ptx import read_ptx, write_ptx

# One 2 x 3 station (3 columns of 2 rows), rotated 90 degrees about z and moved by (10, 20, 1).
HEADER = """3
2
10 20 1
0 1 0
-1 0 0
0 0 1
0 1 0 0
-1 0 0 0
0 0 1 0
10 20 1 1
"""
POINTS = """1 0 0 0.25 255 0 0
0 0 0 0.500000 0 0 0
2 0 0 0.5 0 255 0
2 1 0 0.75 0 0 255
3 0 0 1.0 10 20 30
0 0 0 0.500000 0 0 0
"""


def write_text(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_reads_station_pose_grid_and_missing(tmp_path):
    s = read(write_text(tmp_path, "a.ptx", HEADER + POINTS))
    assert s.n_points == 4
    scan = s.scans[0]
    assert scan.grid_shape == (2, 3)
    # line k -> column k // 2, row k % 2 -> cell row * 3 + column
    assert scan.grid_index.tolist() == [0, 1, 4, 2]
    # local x axis maps to common +y (row-vector layout: p . M + t)
    np.testing.assert_allclose(s.positions[0], [10, 21, 1])
    np.testing.assert_allclose(s.positions[2], [9, 22, 1])
    np.testing.assert_allclose(scan.origin, [10, 20, 1])
    np.testing.assert_allclose(scan.pose[:3, :3] @ [1, 0, 0], [0, 1, 0])
    assert s.colors.tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]]
    np.testing.assert_allclose(s.intensity, [0.25, 0.5, 0.75, 1.0])


def test_two_stations_and_round_trip(tmp_path):
    path = write_text(tmp_path, "two.ptx", HEADER + POINTS + HEADER.replace("10 20 1 1", "-5 0 2 1") + POINTS)
    s = read_ptx(path)
    assert [x.n_points for x in s.scans] == [4, 4]
    np.testing.assert_allclose(s.positions[4], [-5, 1, 2])
    out = tmp_path / "out.ptx"
    write_ptx(out, s)
    t = read(out)
    np.testing.assert_allclose(t.positions, s.positions, atol=2e-6)
    assert (t.colors == s.colors).all()
    np.testing.assert_allclose(t.intensity, s.intensity, atol=1e-6)
    for a, b in zip(s.scans, t.scans):
        assert a.grid_shape == b.grid_shape
        assert (a.grid_index == b.grid_index).all()
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)


def test_header_pose_that_disagrees_with_the_transform_is_reconciled_and_said(tmp_path):
    """The header's scanner position and axes should be where the 4x4 puts the scanner. A file
    whose 4x4 registers the points but whose header says otherwise gets the scanner at the
    4x4's translation (the points are in the scanner's frame); one whose 4x4 is the identity
    holds registered points, and the header places the scanner. Either way a warning names the
    file, the station and the line."""
    assert "warnings" not in read(write_text(tmp_path, "ok.ptx", HEADER + POINTS)).metadata
    wrong_header = HEADER.replace("10 20 1\n0 1 0\n-1 0 0", "0 0 0\n1 0 0\n0 1 0", 1)
    s = read(write_text(tmp_path, "moved.ptx", wrong_header + POINTS))
    np.testing.assert_allclose(s.positions[0], [10, 21, 1])          # registered with the 4x4
    np.testing.assert_allclose(s.scans[0].origin, [10, 20, 1])       # not the header's 0 0 0
    (warning,) = s.metadata["warnings"]
    assert "moved.ptx, station 0 (line 3)" in warning and "4x4" in warning

    identity = "\n".join(HEADER.splitlines()[:6] + ["1 0 0 0", "0 1 0 0", "0 0 1 0", "0 0 0 1"]) + "\n"
    s = read(write_text(tmp_path, "registered.ptx", identity + POINTS))
    np.testing.assert_allclose(s.positions[0], [1, 0, 0])            # kept as stored
    np.testing.assert_allclose(s.scans[0].origin, [10, 20, 1])
    np.testing.assert_allclose(s.scans[0].pose[:3, :3] @ [1, 0, 0], [0, 1, 0])   # the header's axes
    np.testing.assert_allclose(s.scans[0].pose[:3, 3], [10, 20, 1])
    (warning,) = s.metadata["warnings"]
    assert "registered.ptx, station 0 (line 3)" in warning and "identity" in warning
    # the streaming reader says the same and places the scanner alike
    from addon.formats.ptx import stream_ptx

    chunks = []
    stream_ptx(tmp_path / "registered.ptx", chunks.append)
    assert chunks[0].metadata["warnings"] == [warning]
    np.testing.assert_allclose(chunks[0].scans[0].pose, s.scans[0].pose)


def test_write_ptx_synthetic_station_without_colour(tmp_path):
    rng = np.random.default_rng(1)
    rows, cols = 4, 5
    cells = np.sort(rng.choice(rows * cols, 12, replace=False))
    local = rng.normal(size=(12, 3)) + 5
    angle = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    pose[:3, 3] = [100.0, -50.0, 3.0]
    positions = transform_points(pose, local)
    s = ScanSet(positions, None, rng.random(12).astype(np.float32), None,
                [Scan("sim", pose, pose[:3, 3].copy(), 0, 12, (rows, cols), cells)], "mem")
    write_ptx(tmp_path / "sim.ptx", s)
    lines = (tmp_path / "sim.ptx").read_text().splitlines()
    assert lines[0] == "5" and lines[1] == "4" and len(lines) == 10 + rows * cols
    assert lines[10:].count("0.000000 0.000000 0.000000 0.500000") == rows * cols - 12
    t = read(tmp_path / "sim.ptx")
    # The file runs column by column, so points come back in that order.
    order = np.argsort(t.scans[0].grid_index)
    np.testing.assert_allclose(t.positions[order], positions, atol=2e-6)
    assert (t.scans[0].grid_index[order] == cells).all()
    assert t.colors is None


@pytest.mark.parametrize("text, match", [
    ("", "empty"),
    (HEADER + POINTS.splitlines(True)[0] * 5, "truncated"),
    (HEADER + POINTS.replace("2 1 0 0.75", "2 x 0 0.75"), "non-numeric"),
    (HEADER + POINTS.replace("2 1 0 0.75 0 0 255", "2 1 0 0.75 0 0"), "values, expected 7"),
    (HEADER + POINTS.replace("2 1 0 0.75", "2 nan 0 0.75"), "NaN"),
    (HEADER[:12], "truncated|header"),
])
def test_bad_input_names_file_and_line(tmp_path, text, match):
    path = write_text(tmp_path, "bad.ptx", text)
    with pytest.raises(ScanFormatError, match=match) as info:
        read(path)
    assert str(path) in str(info.value)


def test_bad_line_number(tmp_path):
    path = write_text(tmp_path, "bad.ptx", HEADER + POINTS.replace("2 1 0 0.75", "2 1 0 zz"))
    with pytest.raises(ScanFormatError, match="line 14") as info:
        read(path)
    assert info.value.line == 14


def test_libptx_real_two_stations(shared_data):
    s = read(shared_data / "ptx-libptx" / "points.ptx")
    assert [x.n_points for x in s.scans] == [673, 90]
    assert [x.grid_shape for x in s.scans] == [(32, 25), (9, 10)]
    np.testing.assert_allclose(s.scans[1].origin, [-16.343402, -4.870179, 2.283744])
    p0 = s.positions[s.scans[0].slice]
    assert 10.1 < p0[:, 0].min() < p0[:, 0].max() < 27.3
    p1 = s.positions[s.scans[1].slice]
    assert -16.97 < p1[:, 0].min() < p1[:, 0].max() < -16.86
    assert 0.08 < s.intensity.min() < s.intensity.max() < 0.58
    assert s.colors.dtype == np.uint8 and s.colors.max() > 50


def test_pump_ptx_matches_pts_point_for_point(shared_data):
    folder = shared_data / "pump-ptx-pts-derived"
    ptx = read(folder / "pump_stride2.ptx")
    pts = read(folder / "pump_stride2.pts")
    assert ptx.n_points == pts.n_points == 38840
    assert ptx.scans[0].grid_shape == (537, 173)
    np.testing.assert_allclose(ptx.positions, pts.positions, atol=1e-6)
    assert (ptx.colors == pts.colors).all()
    # PTS stores round(I * 4095) - 2048.
    np.testing.assert_allclose(ptx.intensity, pts.intensity, atol=1.0 / 4095)
