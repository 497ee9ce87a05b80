"""Is an image file whole? Full structural checks of PNG and OpenEXR files (no bpy).

A film frame counts as finished only when its file decodes completely: a full disk left
truncated PNGs that started with a valid signature (the old check) and 0-byte frames.

* PNG: every chunk's length and CRC, IHDR first, IEND last and at the very end of the file, and
  the IDAT stream inflates to exactly the bytes the header's size, colour type and bit depth
  need (non-interlaced; for Adam7 the stream must inflate to its end).
* OpenEXR: magic, the header's attributes, the chunk offset table, and every chunk lying inside
  the file, for single-part scan-line and tiled images; other layouts (multi-part, deep) are
  opened and fully read through the ``OpenEXR`` module when it is installed.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXR_MAGIC = b"\x76\x2f\x31\x01"

_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}           # PNG colour type -> samples per pixel
_EXR_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 16, 8: 32, 9: 256}


def png_is_whole(path) -> bool:
    """True when ``path`` is a complete, uncorrupted PNG (see the module docstring)."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return False
    if not data.startswith(PNG_SIGNATURE):
        return False
    pos = len(PNG_SIGNATURE)
    header = None
    inflater = zlib.decompressobj()
    inflated = 0
    ended = False
    while pos + 12 <= len(data):
        length, kind = struct.unpack_from(">I4s", data, pos)
        end = pos + 12 + length
        if end > len(data):
            return False
        body = data[pos + 8:pos + 8 + length]
        if zlib.crc32(kind + body) != struct.unpack_from(">I", data, end - 4)[0]:
            return False
        if header is None and kind != b"IHDR":
            return False
        if kind == b"IHDR":
            if length != 13:
                return False
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            try:
                inflated += len(inflater.decompress(body))
            except zlib.error:
                return False
        elif kind == b"IEND":
            ended = end == len(data)
            break
        pos = end
    if header is None or not ended or not inflater.eof:
        return False
    width, height, depth, colour, _, _, interlace = header
    if colour not in _CHANNELS or width == 0 or height == 0:
        return False
    if interlace:
        return True                         # Adam7 sizes vary per pass; the stream ended whole
    row = (width * _CHANNELS[colour] * depth + 7) // 8
    return inflated == height * (1 + row)


def _exr_attributes(data, pos):
    """The header's attributes from ``pos`` as {name: (type, bytes)}, and the position after."""
    attributes = {}
    while True:
        if pos >= len(data):
            raise ValueError("header runs past the end")
        if data[pos] == 0:
            return attributes, pos + 1
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        size = struct.unpack_from("<i", data, type_end + 1)[0]
        start = type_end + 5
        if size < 0 or start + size > len(data):
            raise ValueError("attribute runs past the end")
        attributes[data[pos:name_end].decode("latin-1")] = (data[name_end + 1:type_end], data[start:start + size])
        pos = start + size


def exr_is_whole(path) -> bool:
    """True when ``path`` is a complete OpenEXR file (see the module docstring)."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return False
    if not data.startswith(EXR_MAGIC) or len(data) < 8:
        return False
    version = struct.unpack_from("<I", data, 4)[0]
    tiled, multipart, deep = version & 0x200, version & 0x1000, version & 0x800
    if multipart or deep:
        return _exr_reads_through_openexr(path)
    try:
        attributes, pos = _exr_attributes(data, 8)
        x0, y0, x1, y1 = struct.unpack("<iiii", attributes["dataWindow"][1])
        compression = attributes["compression"][1][0]
        if tiled:
            tx, ty = struct.unpack_from("<II", attributes["tiles"][1], 0)
            mode = attributes["tiles"][1][8] & 0x0F
            if mode != 0 or tx == 0 or ty == 0:
                return _exr_reads_through_openexr(path)     # mip/rip maps: let OpenEXR judge
            n_chunks = -(-(x1 - x0 + 1) // tx) * -(-(y1 - y0 + 1) // ty)
            chunk_head = 20
        else:
            n_chunks = -(-(y1 - y0 + 1) // _EXR_LINES[compression])
            chunk_head = 8
        if n_chunks <= 0 or pos + 8 * n_chunks > len(data):
            return False
        offsets = struct.unpack_from(f"<{n_chunks}Q", data, pos)
        for offset in offsets:
            if offset + chunk_head > len(data):
                return False
            size = struct.unpack_from("<i", data, offset + chunk_head - 4)[0]
            if size < 0 or offset + chunk_head + size > len(data):
                return False
    except (KeyError, ValueError, IndexError, struct.error):
        return False
    return True


def _exr_reads_through_openexr(path) -> bool:
    try:
        import OpenEXR
    except ImportError:
        return False
    try:
        with OpenEXR.File(str(path)) as f:
            for part in f.parts:
                for channel in part.channels.values():
                    channel.pixels                    # decodes every chunk
    except Exception:
        return False
    return True


def image_is_whole(path) -> bool:
    """PNG or EXR by suffix (any other file: present and non-empty)."""
    path = Path(path)
    if path.suffix.lower() == ".png":
        return png_is_whole(path)
    if path.suffix.lower() == ".exr":
        return exr_is_whole(path)
    try:
        return path.stat().st_size > 0
    except OSError:
        return False
