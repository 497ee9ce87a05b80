"""Counts read from a file are checked against the file's size before anything is allocated.

Each hostile file is read in :class:`tests.hostile.Sandbox` (a forked child with bounded address
space), so a regression shows up as a failed assertion, not as a machine out of memory.
"""

import struct

import numpy as np
import pytest

from addon.core import camera_path as cpath
from addon.formats import ScanFormatError, read
from tests.hostile import Sandbox

LAS = "las-autzen/1.2-with-color.las"
LAZ = "las-autzen/autzen_trim.laz"


@pytest.fixture(scope="module")
def sandbox(shared_data, tmp_path_factory):
    ply = tmp_path_factory.mktemp("warm") / "warm.ply"
    ply.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
                    b"property float y\nproperty float z\nelement face 1\n"
                    b"property list uchar int vertex_indices\nend_header\n" + bytes(12)
                    + b"\x03" + bytes(12))
    with Sandbox([("scan", ply), ("scan", shared_data / LAS), ("scan", shared_data / LAZ)],
                 limit_mb=400) as box:
        yield box


def _refused(result, path):
    assert result["outcome"] == "error" and result["is_value_error"], result
    assert str(path) in result["message"], result
    assert result["peak_mb"] < 200, result


def _binary_ply_with_faces(tmp_path, n_faces):
    path = tmp_path / f"faces_{n_faces}.ply"
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face %d\n"
            b"property list uchar int vertex_indices\nend_header\n" % n_faces)
    body = np.arange(9, dtype="<f4").tobytes() + b"\x03" + np.arange(3, dtype="<i4").tobytes()
    path.write_bytes(head + body)
    return path


@pytest.mark.parametrize("n_faces", [200_000_000, 4_000_000_000])
def test_binary_ply_face_count_after_the_vertices(sandbox, tmp_path, n_faces):
    # 200 M faces allocated 3.3 GB before failing, 4e9 ended in a MemoryError traceback
    path = _binary_ply_with_faces(tmp_path, n_faces)
    assert path.stat().st_size < 300
    result = sandbox.read(path)
    _refused(result, path)
    assert "truncated" in result["message"] and "face" in result["message"]


def test_binary_ply_with_honest_faces_still_reads(tmp_path):
    assert read(_binary_ply_with_faces(tmp_path, 1)).n_points == 3


def test_ascii_ply_vertex_count_larger_than_the_file(sandbox, tmp_path):
    path = tmp_path / "many.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3000000000\nproperty float x\n"
                     b"property float y\nproperty float z\nend_header\n0 0 0\n")
    _refused(sandbox.read(path), path)


def _patched(shared_data, tmp_path, name, offset, fmt, value):
    data = bytearray((shared_data / name).read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path = tmp_path / name.split("/")[-1]
    path.write_bytes(bytes(data))
    return path


def test_las_point_count_0xffffffff(sandbox, shared_data, tmp_path):
    # the legacy point count (LAS 1.2) sits at byte 107 of the header; it tried 96 GiB
    path = _patched(shared_data, tmp_path, LAS, 107, "<I", 0xFFFFFFFF)
    result = sandbox.read(path)
    _refused(result, path)
    assert "4294967295" in result["message"] and "1065" in result["message"]


def test_laz_point_count_0xffffffff(sandbox, shared_data, tmp_path):
    path = _patched(shared_data, tmp_path, LAZ, 107, "<I", 0xFFFFFFFF)
    result = sandbox.read(path)
    _refused(result, path)


def test_las_header_count_smaller_than_the_file_reads_all_and_says_so(shared_data, tmp_path):
    full = read(shared_data / LAS)
    path = _patched(shared_data, tmp_path, LAS, 107, "<I", 500)
    scan_set = read(path)
    assert scan_set.n_points == full.n_points == 1065       # nothing silently dropped
    np.testing.assert_array_equal(scan_set.positions, full.positions)
    (warning,) = scan_set.metadata["warnings"]
    assert "500" in warning and "1065" in warning


def test_las_truncated_points_are_an_error(shared_data, tmp_path):
    data = (shared_data / LAS).read_bytes()
    path = tmp_path / "cut.las"
    path.write_bytes(data[:-100])
    with pytest.raises(ScanFormatError, match="truncated.*1065"):
        read(path)


@pytest.mark.parametrize("offset, value, message", [
    (147, 0.0, "z scale factor is 0.0"),                  # every z would be the offset
    (131, float("nan"), "x scale factor is nan"),
    (139, -0.01, "y scale factor is -0.01"),               # the axis mirrored
    (155, float("inf"), "x offset is inf"),
    (131, 1e9, "coordinates reach 6.39e\\+16"),           # decodes, but to no place on Earth
    (163, 1e300, "coordinates reach 1e\\+300"),
])
def test_las_corrupt_scale_or_offset_is_an_error_naming_the_header(shared_data, tmp_path, offset, value,
                                                                    message):
    # LAS has no checksum: a corrupt scale or offset decodes without complaint unless checked
    path = _patched(shared_data, tmp_path, LAS, offset, "<d", value)
    with pytest.raises(ScanFormatError, match=f"{path.name}.*{message}"):
        read(path)
    from addon.formats.las import stream_las
    with pytest.raises(ScanFormatError, match=message):       # the tiled path, chunk by chunk
        stream_las(path, lambda chunk: None)


def test_las_points_outside_the_header_box_read_with_a_warning(shared_data, tmp_path):
    full = read(shared_data / LAS)
    low_x = float(full.positions[:, 0].min())
    # the header's max x (byte 179) put 10 % of the span below the points' own maximum
    span = float(np.ptp(full.positions[:, 0]))
    path = _patched(shared_data, tmp_path, LAS, 179, "<d", low_x + 0.9 * span)
    scan_set = read(path)
    np.testing.assert_array_equal(scan_set.positions, full.positions)
    (warning,) = scan_set.metadata["warnings"]
    assert "outside the header's bounds" in warning and path.name in warning
    assert "warnings" not in full.metadata


def _camera_path(tmp_path, **fields):
    import json
    doc = {"scanreel_camera_path": cpath.SCHEMA_VERSION, "keyframes": [
        {"frame": 1, "location": [0, -5, 1], "look_at": [0, 0, 0]},
        {"frame": 20, "location": [5, 0, 1], "look_at": [0, 0, 0]}]}
    doc.update(fields)
    path = tmp_path / "path.json"
    path.write_text(json.dumps(doc))
    return path


def test_camera_path_frames_past_blenders_last_frame(sandbox, tmp_path):
    # frame_end 10**9 allocated 8 GB of per-frame arrays; Blender renders no frame past 1048574
    path = _camera_path(tmp_path, frame_end=10 ** 9)
    result = sandbox.read(path, kind="camera_path")
    _refused(result, path)
    assert "1048574" in result["message"]
    with pytest.raises(cpath.CameraPathError, match="line"):
        cpath.read_path(_camera_path(tmp_path, frame_end=cpath.MAX_FRAME + 1))
    assert cpath.read_path(_camera_path(tmp_path, frame_end=cpath.MAX_FRAME)).frame_range[1] == \
        cpath.MAX_FRAME
    with pytest.raises(cpath.CameraPathError, match="frames -1048574-1048574"):
        cpath.read_path(_camera_path(tmp_path, frame_start=-cpath.MAX_FRAME - 1))


def test_camera_path_huge_numbers_are_messages(tmp_path):
    path = tmp_path / "big.json"
    text = _camera_path(tmp_path).read_text().replace('"frame": 20', '"frame": 1' + "0" * 400)
    path.write_text(text)
    with pytest.raises(cpath.CameraPathError, match="must be a number"):
        cpath.read_path(path)
    path.write_text(text.replace('"frame": 1' + "0" * 400, '"frame": 1' + "0" * 5000))
    with pytest.raises(cpath.CameraPathError, match=str(path).replace("\\", "\\\\")):
        cpath.read_path(path)
    path.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(cpath.CameraPathError):
        cpath.read_path(path)
