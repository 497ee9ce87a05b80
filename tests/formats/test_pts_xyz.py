"""PTS and XYZ/TXT/CSV readers, the text parser, PTS export and the large-coordinate round trip."""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet
from addon.formats import ScanFormatError, read, recentre_offset, write
from addon.formats.text import NumericText

PTS = """3
1.5 2.25 -3 -2048 10 20 30
4e2 -5.5E-1 6 2047 40 50 60
.5 +7 8.125 0 70 80 90
"""


def put(tmp_path, name, text, mode="w"):
    path = tmp_path / name
    if mode == "wb":
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def test_pts_values_intensity_colour(tmp_path):
    s = read(put(tmp_path, "a.pts", PTS))
    np.testing.assert_array_equal(s.positions, [[1.5, 2.25, -3], [400, -0.55, 6], [0.5, 7, 8.125]])
    np.testing.assert_allclose(s.intensity, [0, 1, 2048 / 4095], rtol=1e-6)
    assert s.colors.tolist() == [[10, 20, 30], [40, 50, 60], [70, 80, 90]]
    assert s.scans[0].grid_shape is None and s.metadata["intensity_encoding"] == "leica_12bit"


def test_parser_matches_python_float_exactly(tmp_path):
    rng = np.random.default_rng(0)
    values = rng.normal(scale=1e4, size=(5000, 3))
    text = "".join("%.6f %.9f %.3e\n" % tuple(v) for v in values)
    s = read(put(tmp_path, "f.xyz", text))
    expected = np.array([[float(t) for t in line.split()] for line in text.splitlines()])
    np.testing.assert_array_equal(s.positions, expected)


def test_pts_several_blocks_crlf_and_blank_lines(tmp_path):
    text = "2\r\n0 0 0\r\n1 1 1\r\n\r\n1\r\n2 2 2\r\n"
    s = read(put(tmp_path, "b.pts", text))
    assert [x.n_points for x in s.scans] == [2, 1]
    np.testing.assert_array_equal(s.positions[2], [2, 2, 2])
    assert s.colors is None and s.intensity is None


def test_pts_without_count_line(tmp_path):
    s = read(put(tmp_path, "c.pts", "1 2 3 4\n5 6 7 8\n9 10 11 12"))
    assert s.n_points == 3 and s.intensity is not None
    np.testing.assert_array_equal(s.positions[-1], [9, 10, 11])


def test_chunk_boundaries_do_not_change_values(tmp_path):
    rng = np.random.default_rng(1)
    values = np.round(rng.normal(size=(3000, 3)) * 1000, 4)
    path = put(tmp_path, "d.pts", f"{len(values)}\n" + "".join("%.4f %.4f %.4f\n" % tuple(v) for v in values))
    for chunk in (61, 97, 4096):
        with NumericText(path, "PTS", chunk_bytes=chunk) as text:
            text.read_line(1)
            got, n = text.read_rows(len(values), 0, width=7)
        np.testing.assert_array_equal(got, values)


@pytest.mark.parametrize("text, match, line", [
    ("", "empty", None),
    ("\n\n", "empty", None),
    ("5\n1 2 3\n4 5 6\n", "truncated", 3),
    ("1\n1 2 3\n4 5 6\n", "more point lines follow", 3),
    ("2\n1 2 3\n4 five 6\n", "non-numeric", 3),
    ("2\n1 2 3\n4 5\n", "2 values, expected 3", 3),
    ("2\n1 2 3\n4 nan 6\n", "NaN", 3),
    ("2\n1 2 3\n4 inf 6\n", "NaN or inf", 3),
    ("2\n1 2 3\n4 1e999 6\n", "non-finite", None),
    ("2.5\n1 2 3\n", "non-negative integer", 1),
    ("2\n1 2\n3 4\n", "expected x y z", None),
    ("999999999\n1 2 3\n", "more than", 1),
    ("9\n1 2 3\n1 2 3\n1 2 3\n", "truncated", 4),
    ("1\n1 2 3 0 300 0 0\n", "0..255", None),
])
def test_pts_bad_input(tmp_path, text, match, line):
    path = put(tmp_path, "bad.pts", text)
    with pytest.raises(ScanFormatError, match=match) as info:
        read(path)
    assert str(path) in str(info.value)
    if line is not None:
        assert info.value.line == line and f"line {line}" in str(info.value)


def test_binary_file_named_pts(tmp_path):
    path = put(tmp_path, "bin.pts", np.arange(1000, dtype=np.float64).tobytes(), mode="wb")
    with pytest.raises(ScanFormatError, match="binary"):
        read(path)


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(ScanFormatError, match="unknown scan file extension"):
        read(put(tmp_path, "a.obj", "v 1 2 3\n"))
    with pytest.raises(ScanFormatError, match="not found"):
        read(tmp_path / "none.pts")


@pytest.mark.parametrize("name, text, roles", [
    ("a.xyz", "1 2 3\n4 5 6\n", ["x", "y", "z"]),
    ("a.txt", "1 2 3 0.5\n4 5 6 0.25\n", ["x", "y", "z", "i"]),
    ("a.csv", "1,2,3,10,20,30\n4,5,6,40,50,60\n", ["x", "y", "z", "r", "g", "b"]),
    ("b.xyz", "1 2 3 0 0 1\n4 5 6 0.6 0.8 0\n", ["x", "y", "z", "nx", "ny", "nz"]),
    ("c.txt", "1\t2\t3\t0.5\t10\t20\t30\n4\t5\t6\t0.1\t1\t2\t3\n", ["x", "y", "z", "i", "r", "g", "b"]),
    ("d.csv", "# exported\nX,Y,Z,Intensity,Red,Green,Blue\n1,2,3,7,10,20,30\n", ["x", "y", "z", "i", "r", "g", "b"]),
    ("e.csv", "Blue;Z;Y;X\n1;2;3;4\n", ["b", "z", "y", "x"]),
])
def test_xyz_layout_detection(tmp_path, name, text, roles):
    s = read(put(tmp_path, name, text))
    assert s.metadata["columns"] == roles
    assert s.positions.shape[1] == 3 and np.isfinite(s.positions).all()


def test_xyz_header_reorders_columns(tmp_path):
    s = read(put(tmp_path, "h.csv", "z,y,x\n3,2,1\n"))
    np.testing.assert_array_equal(s.positions, [[1, 2, 3]])


def test_xyz_decimal_comma_and_override(tmp_path):
    s = read(put(tmp_path, "eu.csv", "1,5;2,25;3\n4;5,5;6\n"))
    np.testing.assert_array_equal(s.positions, [[1.5, 2.25, 3], [4, 5.5, 6]])
    s = read(put(tmp_path, "o.txt", "9 1 2 3\n9 4 5 6\n"), columns="_ x y z")
    np.testing.assert_array_equal(s.positions, [[1, 2, 3], [4, 5, 6]])
    with pytest.raises(ScanFormatError, match="columns="):
        read(put(tmp_path, "o2.txt", "1 2 3\n"), columns="x y")


@pytest.mark.parametrize("text, match", [
    ("", "empty"), ("x y z\n", "only a header"), ("1 2\n3 4\n", "at least x y z"),
    ("1 2 3\n4 5 6 7\n", "expected 3"), ("1 2 3\n4 5 six\n", "non-numeric"),
])
def test_xyz_bad_input(tmp_path, text, match):
    with pytest.raises(ScanFormatError, match=match):
        read(put(tmp_path, "bad.xyz", text))


def test_pts_export_round_trip(tmp_path):
    s = read(put(tmp_path, "a.pts", PTS))
    write(tmp_path / "b.pts", s)
    t = read(tmp_path / "b.pts")
    np.testing.assert_allclose(t.positions, s.positions, atol=1e-6)
    np.testing.assert_allclose(t.intensity, s.intensity, atol=0.5 / 4095)
    assert (t.colors == s.colors).all()


def test_large_coordinates_round_trip_exact_to_a_millimetre(tmp_path):
    rng = np.random.default_rng(3)
    positions = np.array([1.0e7, 2.0e7, 100.0]) + rng.uniform(0, 50, size=(2000, 3))
    positions = np.round(positions, 4)
    s = ScanSet(positions, None, None, None, [Scan("s", np.eye(4), np.zeros(3), 0, 2000)], "mem")
    offset = recentre_offset(positions)
    assert offset.tolist() == np.floor(positions.min(axis=0)).tolist()
    # What Blender keeps: float32 positions relative to the offset.
    local = (positions - offset).astype(np.float32)
    assert np.abs(local.astype(np.float64) + offset - positions).max() < 1e-3
    # Without the offset float32 would be metres off.
    assert np.abs(positions.astype(np.float32).astype(np.float64) - positions).max() > 0.1
    relative = ScanSet(local.astype(np.float64), None, None, None, s.scans, "mem")
    for name in ("r.ply", "r.pts"):
        write(tmp_path / name, relative, offset=offset)
        back = read(tmp_path / name)
        assert np.abs(back.positions - positions).max() < 1e-3


def test_progress_reports_fractions(tmp_path, monkeypatch):
    from addon.formats import text as text_module
    monkeypatch.setattr(text_module, "CHUNK_BYTES", 4096)
    path = put(tmp_path, "p.xyz", "".join("%d.5 2 3\n" % k for k in range(20000)))
    calls = []
    s = read(path, progress=lambda fraction, message: calls.append((fraction, message)))
    assert s.n_points == 20000
    np.testing.assert_array_equal(s.positions[-1], [19999.5, 2, 3])
    seen = [f for f, _ in calls]
    assert len(seen) > 20 and seen[-1] == 1.0 and seen == sorted(seen)
    assert all(0 <= f <= 1 for f in seen) and all(isinstance(m, str) for _, m in calls)


def test_unknown_read_options_are_errors_naming_them(tmp_path):
    path = put(tmp_path, "p.xyz", "1 2 3\n4 5 6\n")
    with pytest.raises(ValueError, match=r"p\.xyz.*unknown read option 'every_nht'"):
        read(path, every_nht=2)
    ptx = tmp_path / "s.ptx"
    write(ptx, read(path))
    with pytest.raises(ValueError, match="'columns'.*for .ptx files"):
        read(ptx, columns="xyz")                       # an XYZ option, not a PTX one
    # a reader without progress still reports completion; the filters still apply
    calls = []
    assert read(path, every_nth=2, progress=lambda f, m: calls.append(f)).n_points == 1
    assert calls[-1] == 1.0


def test_format_rows_matches_printf():
    from addon.formats.text import format_rows
    rng = np.random.default_rng(5)
    values = rng.normal(scale=100, size=(20000, 4))
    values[::7] *= 1e5
    values[::11] = np.round(values[::11])
    values[5] = [9.9999995, 0.5, -0.25, 254.5]
    decimals = (6, 6, 3, 0)
    got = format_rows(values, decimals).decode().split()
    fmt = "%.6f %.6f %.3f %.0f\n"
    expected = (fmt * len(values) % tuple(values.ravel())).split()
    # Only difference allowed: "-0" / "-0.000" is written without the sign.
    assert [g for g, e in zip(got, expected) if g != e and g != e.lstrip("-")] == []
    assert len(got) == len(expected)
    # Out of the int64 range the writer falls back to printf.
    assert format_rows(np.array([[1e300, np.nan]]), (2, 2)) == ("%.2f %.2f\n" % (1e300, np.nan)).encode()


def test_utf8_byte_order_mark_is_skipped(tmp_path):
    s = read(put(tmp_path, "bom.pts", b"\xef\xbb\xbf2\n1 2 3\n4 5 6\n", mode="wb"))
    assert s.n_points == 2
    s = read(put(tmp_path, "bom.xyz", b"\xef\xbb\xbf1 2 3\n4 5 6\n", mode="wb"))
    np.testing.assert_array_equal(s.positions, [[1, 2, 3], [4, 5, 6]])
    s = read(put(tmp_path, "bom.csv", b"\xef\xbb\xbfx,y,z\n1,2,3\n", mode="wb"))
    np.testing.assert_array_equal(s.positions, [[1, 2, 3]])


def test_pts_leading_comment_lines(tmp_path):
    s = read(put(tmp_path, "cc.pts", "//X Y Z R G B\n# more\n2\n1 2 3 10 20 30\n4 5 6 40 50 60\n"))
    assert s.n_points == 2 and s.colors[1].tolist() == [40, 50, 60]
    with pytest.raises(ScanFormatError, match="line 4"):
        read(put(tmp_path, "cc2.pts", "//X Y Z\n2\n1 2 3\n4 5 x\n"))
