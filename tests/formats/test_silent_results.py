"""Readers and writers that used to give silently wrong results."""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet
from addon.formats import ScanFormatError, read, write


def _scan_set(n, intensity=None, colors=None):
    positions = np.random.default_rng(0).random((n, 3)) * 10
    return ScanSet(positions, colors, intensity, None, [Scan("s", np.eye(4), np.zeros(3), 0, n)],
                   "test", {})


@pytest.mark.parametrize("low", [0.0, 0.3, 0.5, 0.51, 0.9])
def test_pts_intensity_round_trip_is_exact(tmp_path, low):
    # all intensities >= 0.5 were written 0..2047 and read back as 12-bit: halved
    intensity = (np.round(np.linspace(low, 1.0, 64) * 4095) / 4095).astype(np.float32)
    path = tmp_path / "i.pts"
    write(path, _scan_set(64, intensity=intensity))
    back = read(path).intensity
    np.testing.assert_allclose(back, intensity, atol=1e-7)


ASCII_RGB = ("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
             "property float z\nproperty {t} red\nproperty {t} green\nproperty {t} blue\nend_header\n")


def test_ascii_ply_uchar_colours_0_and_1_are_not_floats(tmp_path):
    path = tmp_path / "c.ply"
    path.write_text(ASCII_RGB.format(t="uchar") + "0 0 0 0 1 1\n1 1 1 1 0 0\n")
    np.testing.assert_array_equal(read(path).colors, [[0, 1, 1], [1, 0, 0]])   # was 0/255
    path.write_text(ASCII_RGB.format(t="float") + "0 0 0 0 1 1\n1 1 1 1 0 0.5\n")
    np.testing.assert_array_equal(read(path).colors, [[0, 255, 255], [255, 0, 128]])


def test_ascii_ply_colour_outside_its_type_is_an_error_with_the_line(tmp_path):
    path = tmp_path / "c.ply"
    path.write_text(ASCII_RGB.format(t="uchar") + "0 0 0 0 1 1\n1 1 1 1 300 0\n")
    with pytest.raises(ScanFormatError, match=r"c\.ply, line 12: vertex 1: colour"):
        read(path)


def test_float_colours_out_of_range_are_clamped_with_a_warning(tmp_path):
    path = tmp_path / "c.ply"
    path.write_text(ASCII_RGB.format(t="float") + "0 0 0 0 255 128\n1 1 1 300 -5 0\n")
    scan_set = read(path)
    np.testing.assert_array_equal(scan_set.colors, [[0, 255, 128], [255, 0, 0]])
    (warning,) = scan_set.metadata["warnings"]
    assert "1 vertices" in warning and "clamped" in warning


PTX_HEAD = "2\n1\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n{r0}\n{r1}\n{r2}\n0 0 0 1\n"
PTX_BODY = "1 0 0 0.5\n0 1 0 0.5\n"


@pytest.mark.parametrize("rows, kind", [
    (("0 0 0 0", "0 0 0 0", "0 0 0 0"), "singular"),
    (("2 0 0 0", "0 2 0 0", "0 0 2 0"), "not a rotation"),
    (("-1 0 0 0", "0 1 0 0", "0 0 1 0"), "not a rotation"),     # a mirror
])
def test_ptx_transform_must_be_a_rotation(tmp_path, rows, kind):
    path = tmp_path / "t.ptx"
    path.write_text(PTX_HEAD.format(r0=rows[0], r1=rows[1], r2=rows[2]) + PTX_BODY)
    with pytest.raises(ScanFormatError, match=rf"t\.ptx, line 7: station 0: .*{kind}"):
        read(path)


def test_ptx_rotation_with_printed_decimals_is_accepted(tmp_path):
    c, s = np.cos(0.3), np.sin(0.3)
    rows = (f"{c:.6f} {s:.6f} 0 0", f"{-s:.6f} {c:.6f} 0 0", "0 0 1 0")
    path = tmp_path / "t.ptx"
    path.write_text(PTX_HEAD.format(r0=rows[0], r1=rows[1], r2=rows[2]) + PTX_BODY)
    assert read(path).n_points == 2


PLY_BAD_HEADERS = [
    ("element vertex \u00b3\n", "bad element line"),                         # int('³') ValueError
    ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     "obj_info num_cols abc\nelement range_grid 1\nproperty list uchar int vertex_indices\n",
     "num_cols"),                                                           # int('abc') ValueError
    ("element vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
     "element range_grid 1\nproperty uchar flag\n", "range_grid has no list"),  # IndexError
]


@pytest.mark.parametrize("header, says", PLY_BAD_HEADERS)
@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_header_errors_name_the_file(tmp_path, header, says, fmt):
    if "no list" in says and fmt != "ascii":
        pytest.skip("a binary range_grid without a list is never walked (no grid, no error)")
    path = tmp_path / "h.ply"
    body = b"0 0 0\n1 0\n" if fmt == "ascii" else bytes(12) + b"\x01" + bytes(4)
    if "no list" in says:
        body = b"0 0 0\n1\n"
    path.write_bytes(f"ply\nformat {fmt} 1.0\n{header}end_header\n".encode("utf-8") + body)
    with pytest.raises(ScanFormatError, match=rf"h\.ply.*{says}"):
        read(path)
