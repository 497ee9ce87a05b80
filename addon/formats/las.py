"""ASPRS LAS and LAZ through laspy (LAZ decoded by lazrs), read in chunks.

Coordinates come out scaled (``X * scale + offset``) in float64. RGB is 16-bit by the
standard, but many writers store 8-bit values in those fields (Autzen does): if no channel
exceeds 255 the values are taken as 8-bit, otherwise the top byte is used. Intensity is 16-bit by
the standard, 8-bit in practice for many sensors: scaled by 255 or 65535 the same way. The whole
file is one :class:`Scan` (aerial and mobile data have no stations). Units may be feet: the WKT
of the CRS, when present, is kept in ``metadata["crs_wkt"]``.

Reference: ASPRS LAS Specification 1.4 R15.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.scanset import Scan, ScanSet
from .errors import ScanFormatError

CHUNK_POINTS = 2_000_000


def read_las(path, *, progress=None, **_ignored) -> ScanSet:
    """Read a LAS or LAZ file.

    Returns
    -------
    ScanSet
        ``positions`` (n, 3) float64, ``colors`` (n, 3) uint8 for point formats with RGB,
        ``intensity`` (n,) float32 0..1, one :class:`Scan` with identity pose.
        ``metadata`` holds ``point_format``, ``version``, ``color_bits`` and ``crs_wkt``.

    Raises
    ------
    ScanFormatError
        Not a LAS/LAZ file, truncated, or LAZ without a decompressor.
    """
    path = str(path)
    try:
        import laspy
    except ImportError as exc:
        raise ScanFormatError(path, f"reading LAS needs the laspy package ({exc})") from None
    try:
        reader = laspy.open(path)
    except Exception as exc:
        raise ScanFormatError(path, f"not a readable LAS/LAZ file ({exc})") from None
    with reader:
        header = reader.header
        n = int(header.point_count)
        dims = set(header.point_format.dimension_names)
        has_rgb = {"red", "green", "blue"} <= dims
        positions = np.empty((n, 3), np.float64)
        raw_rgb = np.empty((n, 3), np.uint16) if has_rgb else None
        raw_intensity = np.empty(n, np.uint16)
        cursor = 0
        try:
            for chunk in reader.chunk_iterator(CHUNK_POINTS):
                k = len(chunk)
                if cursor + k > n:
                    raise ScanFormatError(path, f"holds more points than its header's {n}")
                positions[cursor:cursor + k, 0] = chunk.x
                positions[cursor:cursor + k, 1] = chunk.y
                positions[cursor:cursor + k, 2] = chunk.z
                raw_intensity[cursor:cursor + k] = chunk.intensity
                if has_rgb:
                    raw_rgb[cursor:cursor + k, 0] = chunk.red
                    raw_rgb[cursor:cursor + k, 1] = chunk.green
                    raw_rgb[cursor:cursor + k, 2] = chunk.blue
                cursor += k
                if progress is not None and n:
                    progress(cursor / n)
        except ScanFormatError:
            raise
        except Exception as exc:
            raise ScanFormatError(path, f"cannot decode point {cursor} ({exc})") from None
        if cursor < n:
            raise ScanFormatError(path, f"truncated: header says {n} points, the file holds {cursor}")
        wkt = None
        for vlr in list(header.vlrs) + list(getattr(reader, "evlrs", None) or []):
            if getattr(vlr, "record_id", None) == 2112 and hasattr(vlr, "string"):
                wkt = vlr.string
        metadata = {"format": "LAZ" if path.lower().endswith(".laz") else "LAS",
                    "point_format": header.point_format.id, "version": str(header.version),
                    "crs_wkt": wkt, "scales": np.asarray(header.scales).tolist(),
                    "offsets": np.asarray(header.offsets).tolist()}
    if not np.isfinite(positions).all():
        raise ScanFormatError(path, "non-finite coordinates")
    colors = None
    if has_rgb:
        if n == 0 or raw_rgb.max() <= 255:
            colors = raw_rgb.astype(np.uint8)
            metadata["color_bits"] = 8
        else:
            colors = (raw_rgb >> 8).astype(np.uint8)
            metadata["color_bits"] = 16
    top = 255.0 if n == 0 or raw_intensity.max() <= 255 else 65535.0
    intensity = (raw_intensity / np.float32(top)).astype(np.float32)
    scan = Scan(Path(path).stem, np.eye(4), np.zeros(3), 0, n)
    scan_set = ScanSet(positions, colors, intensity, None, [scan], path, metadata)
    scan_set.validate()
    return scan_set
