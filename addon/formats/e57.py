"""ASTM E57 scans through pye57 (libE57Format): every scan, its pose, grid, colour and intensity.

Each ``data3D`` scan becomes one :class:`Scan`. Points are read in the scan's own frame
(``read_scan_raw``), invalid ones (``cartesianInvalidState != 0``) dropped, spherical
coordinates converted when the scan has no Cartesian ones, and the pose (rotation quaternion +
translation) applied here in float64. ``rowIndex``/``columnIndex`` give the grid: row 0 is the
lowest elevation, as E57 stores it. Intensity is scaled to 0..1 with the scan's
``intensityLimits``.

Reference: ASTM E2807-11, "Standard Specification for 3D Imaging Data Exchange, Version 1.0".
"""

from __future__ import annotations

import numpy as np

from ..core.scanset import Scan, ScanSet
from .errors import ScanFormatError
from .ptx import _intensity_to_unit


def _number(node):
    """Value of an E57 Integer, ScaledInteger or Float node."""
    if hasattr(node, "scaledValue"):
        return float(node.scaledValue())
    return float(node.value())


def _limits(header, group, low, high):
    try:
        node = header.node[group]
        return _number(node[low]), _number(node[high])
    except Exception:  # the group or the child is optional
        return None


def _record_bits(prototype) -> int:
    """Bits one record of a compressed vector takes at least (E57 bit-packs each field).

    prototype : the ``points`` prototype StructureNode. Floats take 32 or 64 bits, integers
    ``ceil(log2(maximum - minimum + 1))`` (a constant field takes none).
    """
    from pye57 import libe57

    bits = 0
    for i in range(prototype.childCount()):
        child = prototype.get(i)
        kind = child.type()
        if kind == libe57.NodeType.E57_FLOAT:
            node = libe57.FloatNode(child)
            bits += 32 if node.precision() == libe57.E57_SINGLE else 64
        elif kind in (libe57.NodeType.E57_INTEGER, libe57.NodeType.E57_SCALED_INTEGER):
            node = (libe57.IntegerNode if kind == libe57.NodeType.E57_INTEGER
                    else libe57.ScaledIntegerNode)(child)
            span = int(node.maximum()) - int(node.minimum()) + 1
            bits += max(span - 1, 0).bit_length()
    return bits


def _check_record_count(path, index, header):
    """Refuse a record count the file cannot hold, before libE57 allocates buffers for it.

    A flipped bit in the XML ``recordCount`` otherwise allocates (fields x count x 8) bytes.
    """
    import os

    count = int(header.point_count)
    try:
        from pye57 import libe57
        bits = _record_bits(libe57.StructureNode(header.points.prototype()))
    except Exception:
        bits = 0
    if count * max(bits, 1) > 8 * os.path.getsize(path):
        raise ScanFormatError(path, f"scan {index} claims {count} points of {bits} bits each, more "
                                    f"than the file's {os.path.getsize(path)} bytes can hold")


def read_e57(path, *, scans=None) -> ScanSet:
    """Read the scans of an E57 file.

    Parameters
    ----------
    path : str or Path
    scans : list of int, optional
        Indices of the scans to read (default: all).

    Returns
    -------
    ScanSet
        ``positions`` (n, 3) float64 registered; ``colors`` (n, 3) uint8 and ``intensity`` (n,)
        float32 when every scan has them; one :class:`Scan` per scan with its pose, origin
        (the pose translation) and, for structured scans, ``grid_shape`` and ``grid_index``.

    Raises
    ------
    ScanFormatError
        The file cannot be opened or decoded by libE57Format, or holds no points.
    """
    path = str(path)
    try:
        import pye57
    except ImportError as exc:  # shipped as a wheel; missing only in a broken install
        raise ScanFormatError(path, f"reading E57 needs the pye57 package ({exc})") from None
    try:
        e57 = pye57.E57(path)
        count = e57.scan_count
    except Exception as exc:
        # libE57 appends pages of debug context; its first line is the reason.
        reason = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        raise ScanFormatError(path, f"not a readable E57 file: {reason}") from None
    indices = range(count) if scans is None else scans
    positions, colors, intensities, records = [], [], [], []
    cursor = 0
    for index in indices:
        if not 0 <= index < count:
            raise ScanFormatError(path, f"scan {index} does not exist (the file has {count})")
        try:
            header = e57.get_header(index)
            _check_record_count(path, index, header)
            raw = e57.read_scan_raw(index, ignore_unsupported_fields=True)
        except ScanFormatError:
            raise
        except Exception as exc:
            raise ScanFormatError(path, f"scan {index} cannot be decoded ({exc})") from None
        if "cartesianX" in raw:
            local = np.column_stack([raw["cartesianX"], raw["cartesianY"], raw["cartesianZ"]])
            invalid = raw.get("cartesianInvalidState")
        elif "sphericalRange" in raw:
            r = raw["sphericalRange"]
            az, el = raw["sphericalAzimuth"], raw["sphericalElevation"]
            local = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az),
                                     r * np.sin(el)])
            invalid = raw.get("sphericalInvalidState")
        else:
            raise ScanFormatError(path, f"scan {index} has neither Cartesian nor spherical coordinates")
        keep = np.ones(len(local), bool) if invalid is None else np.asarray(invalid) == 0
        keep &= np.isfinite(local).all(axis=1)
        local = local[keep].astype(np.float64)
        pose = np.eye(4)
        if header.has_pose():
            pose[:3, :3] = np.asarray(header.rotation_matrix, np.float64)
            pose[:3, 3] = np.asarray(header.translation, np.float64)
        positions.append(local @ pose[:3, :3].T + pose[:3, 3])
        if all(k in raw for k in ("colorRed", "colorGreen", "colorBlue")):
            rgb = np.column_stack([raw["colorRed"], raw["colorGreen"], raw["colorBlue"]])[keep]
            limits = _limits(header, "colorLimits", "colorRedMinimum", "colorRedMaximum")
            top = limits[1] if limits else float(rgb.max(initial=0))
            if top > 255:
                rgb = rgb * (255.0 / top)
            colors.append(np.clip(np.round(rgb), 0, 255).astype(np.uint8))
        else:
            colors.append(None)
        if "intensity" in raw:
            values = np.asarray(raw["intensity"], np.float64)[keep]
            limits = _limits(header, "intensityLimits", "intensityMinimum", "intensityMaximum")
            if limits and limits[1] > limits[0]:
                intensities.append(np.clip((values - limits[0]) / (limits[1] - limits[0]), 0, 1)
                                   .astype(np.float32))
            else:
                intensities.append(_intensity_to_unit(values)[0])
        else:
            intensities.append(None)
        grid_shape = grid_index = None
        if "rowIndex" in raw and "columnIndex" in raw:
            rows = np.asarray(raw["rowIndex"], np.int64)[keep]
            cols = np.asarray(raw["columnIndex"], np.int64)[keep]
            bounds = _limits(header, "indexBounds", "rowMaximum", "columnMaximum")
            n_rows = int(max(bounds[0] if bounds else 0, rows.max(initial=-1))) + 1
            n_cols = int(max(bounds[1] if bounds else 0, cols.max(initial=-1))) + 1
            grid_shape, grid_index = (n_rows, n_cols), rows * n_cols + cols
        try:
            name = header["name"].value()
        except Exception:
            name = f"scan{index}"
        n = len(local)
        records.append(Scan(name, pose, pose[:3, 3].copy(), cursor, cursor + n, grid_shape, grid_index))
        cursor += n
    if not records or cursor == 0:
        raise ScanFormatError(path, "the E57 file holds no points")
    scan_set = ScanSet(
        np.concatenate(positions),
        None if any(c is None for c in colors) else np.concatenate(colors),
        None if any(i is None for i in intensities) else np.concatenate(intensities),
        None, records, path, {"format": "E57", "scan_count": count})
    scan_set.validate()
    return scan_set


def stream_e57(path, emit):
    """Read an E57 file one scan at a time: ``emit(chunk)`` gets one ScanSet per scan, as
    :func:`read_e57` reads it (registered, intensity already 0..1), so peak memory is the largest
    scan's, not the file's (libE57Format decodes a scan whole). Scans with no records are
    skipped; returns None (no intensity transform is left to do).
    """
    path = str(path)
    try:
        import pye57
    except ImportError as exc:
        raise ScanFormatError(path, f"reading E57 needs the pye57 package ({exc})") from None
    try:
        e57 = pye57.E57(path)
        counts = [int(e57.get_header(k).point_count) for k in range(e57.scan_count)]
    except Exception as exc:
        reason = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        raise ScanFormatError(path, f"not a readable E57 file: {reason}") from None
    if not any(counts):
        raise ScanFormatError(path, "the E57 file holds no points")
    for index, count in enumerate(counts):
        if count:
            emit(read_e57(path, scans=[index]))
    return None
