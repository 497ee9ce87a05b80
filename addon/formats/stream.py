"""Scan files read in chunks, never whole, for the out-of-core tiles (:mod:`addon.core.tiles`).

:func:`stream_scan` hands a file's points to a callback as a sequence of ScanSet chunks: PTS,
PTX and ASCII tables one parse block (256 k lines) at a time, LAS/LAZ a million points at a
time, E57 one scan at a time (libE57Format decodes a scan whole). A station may continue over
several chunks (same Scan name, pose and grid shape). Intensity is left raw where its encoding
depends on the whole file's range; the returned ``(shift, scale)`` turns it into the 0..1 the
in-memory reader gives, ``clip((raw + shift) * scale, 0, 1)``.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ScanFormatError

#: Suffixes :func:`stream_scan` reads in chunks; other formats are read whole by the caller.
STREAMED = (".pts", ".ptx", ".xyz", ".txt", ".csv", ".las", ".laz", ".e57")


def stream_scan(path, emit, up_axis=None, **options):
    """Read ``path`` chunk by chunk into ``emit(ScanSet)``; returns the intensity ``(shift,
    scale)`` or None. ``options`` go to the reader (``columns=`` etc. for ASCII tables).
    ``up_axis``: the file axis that points up (:data:`addon.core.up_axis.UP_AXES`), each chunk
    turned to Z-up as :func:`addon.formats.read` turns a whole scan. "auto" is Z here: guessing
    a turntable's axis needs every station's pose before the first point, and the files that
    are streamed are terrestrial and airborne scans, which are levelled (Z-up).
    Raises ScanFormatError as the in-memory readers do.
    """
    path = str(path)
    suffix = Path(path).suffix.lower()
    if not Path(path).is_file():
        raise ScanFormatError(path, "no such file")
    if up_axis is not None and str(up_axis).upper() not in ("Z", "AUTO"):
        from ..core.up_axis import rotate_up, up_rotation

        up_rotation(up_axis)            # a bad name fails before the file is read
        target = emit
        emit = lambda chunk: target(rotate_up(chunk, up_axis))  # noqa: E731
    if suffix == ".pts":
        from .pts import stream_pts
        return stream_pts(path, emit, **options)
    if suffix == ".ptx":
        from .ptx import stream_ptx
        return stream_ptx(path, emit, **options)
    if suffix in (".xyz", ".txt", ".csv"):
        from .xyz import stream_xyz
        return stream_xyz(path, emit, **options)
    if suffix in (".las", ".laz"):
        from .las import stream_las
        return stream_las(path, emit, **options)
    if suffix == ".e57":
        from .e57 import stream_e57
        return stream_e57(path, emit, **options)
    raise ScanFormatError(path, f"cannot stream {suffix or 'this'} files; streamed are {' '.join(STREAMED)}")
