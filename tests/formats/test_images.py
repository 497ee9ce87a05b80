"""addon.formats.images: a frame is whole only when every byte of it is there and right."""

import struct
import zlib

import numpy as np
import pytest

from addon.formats.images import exr_is_whole, image_is_whole, png_is_whole


def _png(width=5, height=4):
    raw = b"".join(b"\0" + bytes(range(3 * width)) for _ in range(height))
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_whole_png(tmp_path):
    path = tmp_path / "f.png"
    path.write_bytes(_png())
    assert png_is_whole(path) and image_is_whole(path)


@pytest.mark.parametrize("cut", [0, 8, 20, 33, 40, -13, -1])
def test_truncated_png_is_not_whole(tmp_path, cut):
    # the old check (8-byte signature) took every one of these as a finished frame
    path = tmp_path / "f.png"
    path.write_bytes(_png()[:cut])
    assert not png_is_whole(path)


def test_flipped_byte_and_short_image_data(tmp_path):
    data = bytearray(_png())
    data[45] ^= 0x40
    path = tmp_path / "f.png"
    path.write_bytes(bytes(data))
    assert not png_is_whole(path)
    # a valid stream that holds fewer rows than the header's height
    good = _png(5, 4)
    path.write_bytes(good.replace(struct.pack(">II", 5, 4), struct.pack(">II", 5, 5), 1))
    assert not png_is_whole(path)


def test_exr_structure(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    path = tmp_path / "f.exr"
    pixels = np.random.default_rng(0).random((9, 7, 3)).astype(np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": pixels}) as f:
        f.write(str(path))
    assert exr_is_whole(path)
    data = path.read_bytes()
    for cut in (4, 100, len(data) - 1):
        path.write_bytes(data[:cut])
        assert not exr_is_whole(path)
