"""ASPRS LAS and LAZ through laspy (LAZ decoded by lazrs), read in chunks.

Coordinates come out scaled (``X * scale + offset``) in float64. RGB is 16-bit by the
standard, but many writers store 8-bit values in those fields (Autzen does): if no channel
exceeds 255 the values are taken as 8-bit, otherwise the top byte is used. Intensity is 16-bit by
the standard, 8-bit in practice for many sensors: scaled by 255 or 65535 the same way. The whole
file is one :class:`Scan` (aerial and mobile data have no stations).

Units may be feet (Autzen is in international feet, state plane data often in US survey feet):
the coordinate system is read from the WKT VLR or, failing that, the GeoTIFF keys
(:mod:`.georef`), and by default x, y, z are converted to metres, Blender's unit. The WKT and EPSG
code are kept in the metadata so an export can write them back. Classification and return number
become point attributes (``classification``, ``return_number``).

Reference: ASPRS LAS Specification 1.4 R15.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..core.scanset import Scan, ScanSet
from . import georef
from .errors import ScanFormatError

CHUNK_POINTS = 2_000_000
# No survey frame reaches this far in any unit (Earth-centred coordinates stay under 2.1e7 feet):
# coordinates beyond it come from a corrupt scale or offset, not from a place
MAX_COORDINATE = 1e9


def _compressed(header) -> bool:
    return bool(getattr(header, "are_points_compressed", False))


def _check_scales(path, header) -> None:
    """Scale factors and offsets that can give coordinates: finite, and the scales above zero.

    Coordinates are ``X * scale + offset`` and LAS has no checksum, so a corrupt scale silently
    flattens an axis (0) or mirrors it (negative), and a NaN one makes every point NaN; the
    header bytes are named so the file can be repaired.
    """
    for axis, scale, offset in zip("xyz", np.asarray(header.scales, float), np.asarray(header.offsets, float)):
        if not (math.isfinite(scale) and scale > 0):
            raise ScanFormatError(path, f"header's {axis} scale factor is {scale!r} (bytes 131-154 hold the "
                                        "x, y, z scales): a corrupt header, coordinates cannot be decoded")
        if not math.isfinite(offset):
            raise ScanFormatError(path, f"header's {axis} offset is {offset!r} (bytes 155-178 hold the "
                                        "x, y, z offsets): a corrupt header")


def _check_coordinates(path, header, positions, warnings) -> None:
    """Decoded (n, 3) ``positions`` against what any survey has and what the header says.

    Beyond ``MAX_COORDINATE`` is an error (a scale or offset gone wrong). Outside the header's
    bounding box by more than 1 % of its size is only a warning: some writers never update the
    box, but it is also what a corrupt scale or offset looks like, so the import reports it.
    """
    if not np.isfinite(positions).all():
        raise ScanFormatError(path, "non-finite coordinates")
    if not len(positions):
        return
    low, high = positions.min(axis=0), positions.max(axis=0)
    reach = float(max(np.abs(low).max(), np.abs(high).max()))
    if reach > MAX_COORDINATE:
        raise ScanFormatError(path, f"coordinates reach {reach:.3g} (header scales "
                                    f"{np.asarray(header.scales).tolist()}, offsets "
                                    f"{np.asarray(header.offsets).tolist()}): no survey frame is "
                                    "that large, so the header's scale or offset is corrupt")
    box_low, box_high = np.asarray(header.mins, float), np.asarray(header.maxs, float)
    if not (np.isfinite(box_low).all() and np.isfinite(box_high).all()):
        return
    slack = 0.01 * (box_high - box_low) + 2 * np.asarray(header.scales, float)
    if (low < box_low - slack).any() or (high > box_high + slack).any():
        warnings.append(f"{Path(path).name}: the points span {low.round(3).tolist()} to "
                        f"{high.round(3).tolist()}, outside the header's bounds "
                        f"{box_low.round(3).tolist()} to {box_high.round(3).tolist()} (a stale "
                        "header box, or a corrupt scale or offset)")


def _checked_point_count(path, header, warnings) -> int:
    """The number of points to read, checked against the file size before anything is allocated.

    An uncompressed file holds ``(end of point data - offset_to_point_data) // record length``
    whole records (the point data ends at the first EVLR in LAS 1.4). A header claiming more
    is a truncated or corrupt file (0xFFFFFFFF tried to allocate 96 GiB): an error. A header
    claiming fewer is usually one its writer never updated after appending points; every
    record is read (nothing in the file is silently dropped) and ``warnings`` says so, for
    the import to report. LAZ counts are bounded while decoding instead (see read_las).
    """
    n = int(header.point_count)
    if _compressed(header):
        bound = _laz_point_bound(path)
        if bound is not None and n > bound:
            raise ScanFormatError(path, f"truncated: header says {n} points, the LAZ chunk table "
                                        f"holds at most {bound}")
        return n
    size = os.path.getsize(path)
    start = int(header.offset_to_point_data)
    end = size
    evlr = int(getattr(header, "start_of_first_evlr", 0) or 0)
    if getattr(header, "number_of_evlrs", 0) and start <= evlr <= size:
        end = evlr
    record = int(header.point_format.size)
    in_file = max(end - start, 0) // record if record > 0 else 0
    if n > in_file:
        raise ScanFormatError(path, f"truncated: header says {n} points, the file holds only "
                                    f"{in_file} whole point records")
    if n < in_file:
        warnings.append(f"{Path(path).name}: header says {n} points but the file holds {in_file} "
                        f"whole point records; all {in_file} were read (a stale header count)")
        header.point_count = in_file
    return in_file


def _check_header_layout(path) -> None:
    """Refuse a header whose sizes the file cannot hold, before laspy walks them.

    A flipped bit in the number of VLRs (4 billion) or in the offset to the point data had laspy
    read variable-length records past the end of the file for minutes.
    """
    import struct

    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(227)
    if len(head) < 227 or head[:4] != b"LASF":
        return                                    # laspy says what is wrong
    header_size, offset_points, n_vlrs = struct.unpack_from("<HII", head, 94)
    if not 227 <= header_size <= offset_points <= size:
        raise ScanFormatError(path, f"header size {header_size} and offset to point data "
                                    f"{offset_points} do not fit a {size}-byte file")
    if n_vlrs * 54 > offset_points - header_size:
        raise ScanFormatError(path, f"header says {n_vlrs} variable-length records, more than the "
                                    f"{offset_points - header_size} bytes before the points can hold")


def _laz_point_bound(path):
    """Most points a LAZ file's chunks can hold (chunks x points per chunk), or None if unknown.

    LASzip stores fixed-size chunks (the ``laszip encoded`` VLR's chunk size) and, at the start
    of the point data, the offset of a chunk table whose header gives the number of chunks.
    A point may compress to less than a byte, so this, not the file size, bounds the count: a
    lying count otherwise had lazrs decode garbage for minutes.
    """
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(227)
            header_size, offset_points = struct.unpack_from("<HI", head, 94)
            n_vlrs = struct.unpack_from("<I", head, 100)[0]
            f.seek(header_size)
            chunk_size = None
            for _ in range(min(n_vlrs, 10000)):
                vlr = f.read(54)
                if len(vlr) < 54:
                    return None
                user_id = vlr[2:18].rstrip(b"\0")
                record_id, length = struct.unpack_from("<HH", vlr, 18)
                body = f.read(length)
                if user_id == b"laszip encoded" and record_id == 22204 and len(body) >= 16:
                    chunk_size = struct.unpack_from("<I", body, 12)[0]
            if chunk_size is None or chunk_size == 0xFFFFFFFF:
                return None                   # variable-size chunks: no fixed bound
            f.seek(offset_points)
            table = struct.unpack("<q", f.read(8))[0]
            if not 0 < table <= os.path.getsize(path) - 8:
                return None
            f.seek(table)
            _, n_chunks = struct.unpack("<II", f.read(8))
    except (OSError, struct.error):
        return None
    return n_chunks * chunk_size


def _grown(array, rows):
    out = np.empty((rows,) + array.shape[1:], array.dtype)
    out[:len(array)] = array
    return out


def _open_reader(laspy, path):
    """``laspy.open(path)``, with any failure turned into the reader's one clear error."""
    try:
        return laspy.open(path)
    except Exception as exc:
        raise ScanFormatError(path, f"not a readable LAS/LAZ file ({exc})") from None


def read_las(path, *, progress=None, convert_units=True) -> ScanSet:
    """Read a LAS or LAZ file.

    Parameters
    ----------
    path : str or Path
    progress : callable(float), optional
    convert_units : bool
        Scale coordinates from the file's linear units (feet, US survey feet) to metres when its
        coordinate system names them. False keeps file units.

    Returns
    -------
    ScanSet
        ``positions`` (n, 3) float64 (metres when converted), ``colors`` (n, 3) uint8 for point
        formats with RGB, ``intensity`` (n,) float32 0..1, one :class:`Scan` with identity pose,
        ``point_attributes`` ``classification`` and ``return_number`` (n,) uint8.
        ``metadata`` holds ``point_format``, ``version``, ``color_bits``, ``crs_wkt``,
        ``crs_epsg``, ``horizontal_unit``/``vertical_unit`` ((name, metres) or None),
        ``unit_scale`` (metres per file unit along x, y, z) and ``converted_to_metres``.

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
    _check_header_layout(path)
    reader = _open_reader(laspy, path)
    with reader:
        header = reader.header
        warnings = []
        _check_scales(path, header)
        n = _checked_point_count(path, header, warnings)
        dims = set(header.point_format.dimension_names)
        has_rgb = {"red", "green", "blue"} <= dims
        # A LAZ count cannot be checked against the file size (a point may compress to less
        # than a byte), so room is made for what the size makes plausible and grown on
        # demand: a lying count costs no more memory than the points really there.
        capacity = min(n, max(CHUNK_POINTS, os.path.getsize(path))) if _compressed(header) else n
        positions = np.empty((capacity, 3), np.float64)
        raw_rgb = np.empty((capacity, 3), np.uint16) if has_rgb else None
        raw_intensity = np.empty(capacity, np.uint16)
        classification = np.empty(capacity, np.uint8)
        return_number = np.empty(capacity, np.uint8)
        cursor = 0
        try:
            for chunk in reader.chunk_iterator(CHUNK_POINTS):
                k = len(chunk)
                if cursor + k > n:
                    raise ScanFormatError(path, f"holds more points than its header's {n}")
                if cursor + k > capacity:
                    capacity = min(n, max(2 * capacity, cursor + k))
                    positions = _grown(positions, capacity)
                    raw_intensity = _grown(raw_intensity, capacity)
                    raw_rgb = _grown(raw_rgb, capacity) if has_rgb else None
                    classification = _grown(classification, capacity)
                    return_number = _grown(return_number, capacity)
                positions[cursor:cursor + k, 0] = chunk.x
                positions[cursor:cursor + k, 1] = chunk.y
                positions[cursor:cursor + k, 2] = chunk.z
                raw_intensity[cursor:cursor + k] = chunk.intensity
                classification[cursor:cursor + k] = chunk.classification
                return_number[cursor:cursor + k] = chunk.return_number
                if has_rgb:
                    raw_rgb[cursor:cursor + k, 0] = chunk.red
                    raw_rgb[cursor:cursor + k, 1] = chunk.green
                    raw_rgb[cursor:cursor + k, 2] = chunk.blue
                cursor += k
                if progress is not None and n:
                    progress(cursor / n, f"{cursor:,} of {n:,} points read")
        except ScanFormatError:
            raise
        except Exception as exc:
            raise ScanFormatError(path, f"cannot decode point {cursor} ({exc})") from None
        if cursor < n:
            raise ScanFormatError(path, f"truncated: header says {n} points, the file holds {cursor}")
        cs = coordinate_system(path, list(header.vlrs) + list(getattr(reader, "evlrs", None) or []))
        metadata = {"format": "LAZ" if path.lower().endswith(".laz") else "LAS",
                    "point_format": header.point_format.id, "version": str(header.version),
                    "scales": np.asarray(header.scales).tolist(),
                    "offsets": np.asarray(header.offsets).tolist()}
        metadata.update(cs.as_metadata())
        _check_coordinates(path, header, positions[:n], warnings)
        if warnings:
            metadata["warnings"] = warnings
    metadata["converted_to_metres"] = bool(convert_units) and georef.convert_to_metres(positions, cs)
    metadata["unit_scale"] = georef.unit_scale(cs) if metadata["converted_to_metres"] else (1.0, 1.0, 1.0)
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
    scan_set = ScanSet(positions, colors, intensity, None, [scan], path, metadata,
                       point_attributes={"classification": classification[:n],
                                         "return_number": return_number[:n]})
    scan_set.validate()
    return scan_set


def coordinate_system(path, vlrs) -> georef.CoordinateSystem:
    """The file's coordinate system: the WKT VLR (2112) if any, else the GeoTIFF keys (34735).

    A WKT that cannot be parsed is kept as text with unknown units rather than failing the read.
    """
    wkt = None
    keys, doubles = None, ()
    for vlr in vlrs:
        record = getattr(vlr, "record_id", None)
        if record == 2112 and getattr(vlr, "string", None):
            wkt = vlr.string
        elif record == 34735 and hasattr(vlr, "geo_keys"):
            keys = {k.id: k.value_offset for k in vlr.geo_keys if k.id}
        elif record == 34736 and hasattr(vlr, "doubles"):
            doubles = [float(getattr(d, "value", d)) for d in vlr.doubles]
    if wkt:
        try:
            return georef.from_wkt(wkt)
        except ValueError:
            return georef.CoordinateSystem(wkt=wkt.strip().rstrip("\x00"))
    if keys:
        return georef.from_geokeys(keys, doubles)
    return georef.CoordinateSystem()


def stream_las(path, emit, *, convert_units=True, chunk_points=1 << 20):
    """Read a LAS or LAZ file chunk by chunk, never whole: ``emit(chunk)`` gets ScanSets of at
    most ``chunk_points`` points (one identity-pose Scan named as :func:`read_las` names it,
    continued over chunks) with positions (metres as in :func:`read_las`), colours and the raw
    16-bit intensity as float32.

    Colours are 8- or 16-bit by the whole file's largest value (as :func:`read_las` decides),
    so a file with RGB is read twice: first only for that maximum. Returns ``(0, 1 / top)``
    with ``top`` 255 or 65535 as :func:`read_las` scales intensity (see
    :func:`addon.formats.pts.stream_pts`). Raises what :func:`read_las` raises.
    """
    path = str(path)
    try:
        import laspy
    except ImportError as exc:
        raise ScanFormatError(path, f"reading LAS needs the laspy package ({exc})") from None
    _check_header_layout(path)

    def chunks():
        reader = _open_reader(laspy, path)
        with reader:
            cursor = 0
            try:
                for chunk in reader.chunk_iterator(chunk_points):
                    yield reader, cursor, chunk
                    cursor += len(chunk)
            except ScanFormatError:
                raise
            except Exception as exc:
                raise ScanFormatError(path, f"cannot decode point {cursor} ({exc})") from None

    reader = _open_reader(laspy, path)
    with reader:
        header = reader.header
        _check_scales(path, header)
        n = _checked_point_count(path, header, [])
        has_rgb = {"red", "green", "blue"} <= set(header.point_format.dimension_names)
        cs = coordinate_system(path, list(header.vlrs) + list(getattr(reader, "evlrs", None) or []))
    rgb_top = 0
    if has_rgb:
        for _, _, chunk in chunks():
            rgb_top = max(rgb_top, int(np.max(chunk.red, initial=0)), int(np.max(chunk.green, initial=0)),
                          int(np.max(chunk.blue, initial=0)))
    shift = 0 if rgb_top <= 255 else 8
    name = Path(path).stem
    intensity_top = 0
    cursor = 0
    for _, _, chunk in chunks():
        k = len(chunk)
        if cursor + k > n:
            raise ScanFormatError(path, f"holds more points than its header's {n}")
        positions = np.column_stack([np.asarray(chunk.x, np.float64), np.asarray(chunk.y, np.float64),
                                     np.asarray(chunk.z, np.float64)])
        _check_coordinates(path, header, positions, [])
        if convert_units:
            georef.convert_to_metres(positions, cs)
        raw_intensity = np.asarray(chunk.intensity)
        intensity_top = max(intensity_top, int(raw_intensity.max(initial=0)))
        colors = None
        if has_rgb:
            colors = (np.column_stack([chunk.red, chunk.green, chunk.blue]).astype(np.uint16) >> shift) \
                .astype(np.uint8)
        emit(ScanSet(positions, colors, raw_intensity.astype(np.float32), None,
                     [Scan(name, np.eye(4), np.zeros(3), 0, k)], path,
                     {"format": "LAZ" if path.lower().endswith(".laz") else "LAS"}))
        cursor += k
    if cursor < n:
        raise ScanFormatError(path, f"truncated: header says {n} points, the file holds {cursor}")
    return 0.0, 1.0 / (255.0 if intensity_top <= 255 else 65535.0)
