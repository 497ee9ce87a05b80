"""Leica PTX: structured (gridded) scans, one or more stations per file, ASCII.

Each station is a 10-line header followed by ``columns * rows`` point lines::

    columns
    rows
    sx sy sz                 scanner position (registered)
    ax ay az                 scanner axis X  \\
    bx by bz                 scanner axis Y   > rotation, as rows
    cx cy cz                 scanner axis Z  /
    m00 m01 m02 0            4x4 transform in row-vector layout:
    m10 m11 m12 0              p_common = p_local . M[:3, :3] + M[3, :3]
    m20 m21 m22 0
    tx  ty  tz  1
    x y z intensity [r g b]  columns * rows lines, column by column, each column bottom to top

A line ``0 0 0 ...`` is a missing return (Cyclone writes ``0 0 0 0.500000 0 0 0``). Points are in
the scanner's local frame; the reader registers them with the 4x4 (column-vector pose = M^T), keeps
only the returns and records each one's grid cell ``row * columns + column``. A header whose
scanner position or axes disagree with the 4x4 is reconciled and said in ``metadata["warnings"]``
(:func:`_scanner_pose`): the scanner origin is what denoising and fusion look along.

Reference: Leica Cyclone "PTX format" notes; libptx (github.com/srajotte/libptx).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from ..core.scanset import Scan, ScanSet
from .atomic import atomic_open
from .errors import ScanFormatError
from .text import NumericText, format_rows

#: Text of a missing return, as Cyclone writes it.
MISSING_LINE = "0 0 0 0.500000 0 0 0"


def intensity_encoding(lo: float, hi: float) -> tuple[float, float, str]:
    """(shift, scale, name) for raw intensities in ``lo .. hi``: 0..1 is ``clip((raw + shift) * scale)``.

    Leica writes -2048..2047 in PTS (and a few PTX writers do too); others write 0..1, 0..255
    or 0..65535. The range decides, since no header says.
    """
    if lo < 0.0:
        return 2048.0, 1.0 / 4095.0, "leica_12bit"
    if hi <= 1.0:
        return 0.0, 1.0, "unit"
    if hi <= 255.0:
        return 0.0, 1.0 / 255.0, "8bit"
    if hi <= 4095.0:
        return 0.0, 1.0 / 4095.0, "12bit"
    return 0.0, 1.0 / 65535.0, "16bit"


class IntensityRange:
    """The range of raw intensities seen over a file read in chunks (:func:`intensity_encoding`
    needs the whole file's, so a streamed reader keeps the raw values and this range)."""

    def __init__(self):
        self.lo, self.hi, self.seen = np.inf, -np.inf, False

    def add(self, values):
        if len(values):
            self.lo = min(self.lo, float(values.min()))
            self.hi = max(self.hi, float(values.max()))
            self.seen = True

    def transform(self):
        """(shift, scale) of :func:`intensity_encoding`, or None when no intensity was seen."""
        return intensity_encoding(self.lo, self.hi)[:2] if self.seen else None


def _intensity_to_unit(raw: np.ndarray, inplace: bool = False) -> tuple[np.ndarray, str]:
    """Scale raw intensities to 0..1 and name the encoding that was detected
    (:func:`intensity_encoding`). With ``inplace`` a float32 input is overwritten instead of
    copied (readers pass their own buffers: no extra array at peak).
    """
    values = np.asarray(raw, dtype=np.float32)
    if values is raw and not inplace:
        values = values.copy()
    if values.size == 0:
        return values, "unit"
    shift, scale, encoding = intensity_encoding(float(values.min()), float(values.max()))
    if encoding == "unit":
        return values, encoding
    if shift:
        values += np.float32(shift)
    values *= np.float32(scale)
    np.clip(values, 0.0, 1.0, out=values)
    return values, encoding


def check_finite(path, values, what="point"):
    """Raise ScanFormatError naming the first row with NaN or inf (e.g. from ``1e999``)."""
    bad = ~np.isfinite(values).all(axis=1) if values.ndim == 2 else ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad))
        raise ScanFormatError(path, f"non-finite value (NaN or inf) in {what} {row}")


@njit(cache=True, nogil=True)
def _station_rows(block, row0, n_rows, n_cols, pose, n_values, positions, grid_index, intensity, colors,
                  m):
    """Keep the returns of one parsed block of a station's point lines, registered.

    ``block`` (k, w) float64 holds lines ``row0 ..``; a line ``0 0 0 ...`` is a miss. Returns go
    to the rows from ``m`` on of ``positions`` (c, 3) float64 (``pose`` (4, 4) applied),
    ``grid_index`` (c,) int64 (``row * n_cols + column``; lines run column by column, each column
    bottom to top), ``intensity`` (c,) float32 and ``colors`` (c, 3) uint8 (RGB truncated), the
    last two when ``n_values`` has them. Returns the row after the last return, or -1 when RGB
    leaves 0..255.
    """
    has_i = n_values == 4 or n_values == 7
    has_rgb = n_values == 6 or n_values == 7
    first_rgb = n_values - 3
    for i in range(block.shape[0]):
        x, y, z = block[i, 0], block[i, 1], block[i, 2]
        if x == 0.0 and y == 0.0 and z == 0.0:
            continue
        if has_rgb:
            for k in range(3):
                v = block[i, first_rgb + k]
                if v < 0.0 or v > 255.0:
                    return -1
                colors[m, k] = np.uint8(v)
        line = row0 + i
        column = line // n_rows
        grid_index[m] = (line - column * n_rows) * n_cols + column
        for j in range(3):
            positions[m, j] = (x * pose[j, 0] + y * pose[j, 1]) + z * pose[j, 2] + pose[j, 3]
        if has_i:
            intensity[m] = block[i, 3]
        m += 1
    return m


class _StationSink:
    """Turns parsed point blocks of one station into registered returns, block by block, so the
    full grid (returns and misses) is never held as float64.

    The arrays are made for every cell the header names (the file size bounds that), but only
    the rows the returns fill are ever touched, so only they take memory."""

    def __init__(self, path, station, n_rows, n_cols, pose):
        self.path, self.station = path, station
        self.n_rows, self.n_cols = n_rows, n_cols
        self.pose = np.ascontiguousarray(pose, dtype=np.float64)
        self.arrays = None      # positions, grid_index, intensity, colors (capacity rows)
        self.kept = 0           # returns so far
        self.count = 0          # lines so far

    def __call__(self, block, row0, n_values):
        if n_values not in (3, 4, 6, 7):
            raise ScanFormatError(self.path, f"station {self.station}: point lines have {n_values} "
                                  f"values; expected x y z [intensity] [r g b]")
        k = len(block)
        if self.arrays is None:
            cap = max(self.n_rows * self.n_cols, row0 + k)
            has_intensity, has_rgb = n_values in (4, 7), n_values in (6, 7)
            self.arrays = (np.empty((cap, 3), np.float64), np.empty(cap, np.int64),
                           np.empty(cap if has_intensity else 0, np.float32),
                           np.empty((cap if has_rgb else 0, 3), np.uint8))
        if self.kept + k > len(self.arrays[1]):            # more lines than the header said
            grow = max(self.kept + k, 2 * len(self.arrays[1]))
            self.arrays = tuple(np.resize(a, (grow,) + a.shape[1:]) if len(a) else a for a in self.arrays)
        m = _station_rows(block, row0, max(self.n_rows, 1), self.n_cols, self.pose, n_values,
                          *self.arrays, self.kept)
        if m < 0:
            raise ScanFormatError(self.path, f"station {self.station}: RGB values must lie in 0..255")
        self.kept = m
        self.count = row0 + k

    def joined(self, n_values):
        """(positions (k, 3), grid_index (k,), intensity (k,) or None, colors (k, 3) or None)."""
        has_intensity, has_rgb = n_values in (4, 7), n_values in (6, 7)
        if self.arrays is None:
            return (np.empty((0, 3)), np.empty(0, np.int64),
                    np.empty(0, np.float32) if has_intensity else None,
                    np.empty((0, 3), np.uint8) if has_rgb else None)
        n = self.kept
        # A station of mostly misses gives its capacity back (the rest never took memory).
        trim = (lambda a: a[:n]) if n >= len(self.arrays[1]) // 2 else (lambda a: a[:n].copy())
        positions, grid_index, intensity, colors = self.arrays
        return (trim(positions), trim(grid_index), trim(intensity) if has_intensity else None,
                trim(colors) if has_rgb else None)


def _read_header(text: NumericText, station: int):
    """The 10 header lines of one station, or None at a clean end of file."""
    if text.at_end():
        return None
    first_line = text.line + 1
    cols = text.read_line(1, what=f"station {station} header (columns)")
    rows = text.read_line(1, what=f"station {station} header (rows)")
    if rows is None:
        raise ScanFormatError(text.path, f"station {station} header is truncated", line=first_line)
    block3, _ = text.read_rows(4, 3, what=f"station {station} header (position/axes)")
    block4, _ = text.read_rows(4, 4, what=f"station {station} header (4x4 transform)")
    if len(block3) < 4 or len(block4) < 4:
        raise ScanFormatError(text.path, f"station {station} header is truncated", line=text.line)
    n_cols, n_rows = cols[0], rows[0]
    if n_cols != int(n_cols) or n_rows != int(n_rows) or n_cols < 0 or n_rows < 0:
        raise ScanFormatError(text.path, f"station {station}: columns/rows must be non-negative "
                              f"integers, got {n_cols:g} x {n_rows:g}", line=first_line)
    n_cols, n_rows = int(n_cols), int(n_rows)
    if n_cols * n_rows * 6 > text.size:
        raise ScanFormatError(text.path, f"station {station}: header says {n_cols} x {n_rows} points, "
                              f"more than the file can hold", line=first_line)
    matrix = block4
    if not np.allclose(matrix[:3, 3], 0.0, atol=1e-6) or abs(matrix[3, 3] - 1.0) > 1e-6:
        raise ScanFormatError(text.path, f"station {station}: the 4x4 transform must end each row with "
                              f"0 and the last with 1 (row-vector layout)", line=first_line + 6)
    rotation = matrix[:3, :3]
    # A singular transform put every point at the origin, a scaled or mirrored one bends the
    # scan: a scanner pose is a rotation (PTX writers print about 6 decimals, hence 1e-4).
    error = np.abs(rotation @ rotation.T - np.eye(3)).max()
    if not error <= 1e-4 or not np.linalg.det(rotation) > 0:
        kind = "singular" if abs(np.linalg.det(rotation)) < 1e-9 else "not a rotation"
        raise ScanFormatError(text.path, f"station {station}: the 4x4 transform's 3x3 part is {kind} "
                              f"(R R^T differs from the identity by {error:.3g}, det "
                              f"{np.linalg.det(rotation):.3g})", line=first_line + 6)
    pose = np.ascontiguousarray(matrix.T)
    position, axis_rows = block3[0].copy(), block3[1:4].copy()
    origin, station_pose, warning = _scanner_pose(text.path, station, pose, position, axis_rows, first_line)
    return n_cols, n_rows, origin, station_pose, axis_rows, pose, first_line, warning


#: How far (m) the header's scanner position may lie from the 4x4's translation, and its axes
#: from the 4x4's rows, before they are taken to disagree (writers print about 6 decimals).
POSITION_TOLERANCE = 1e-3
AXES_TOLERANCE = 1e-3


def _scanner_pose(path, station, pose, position, axis_rows, first_line):
    """Reconcile the header's scanner position and axes with its 4x4 transform.

    They should agree: the header gives the scanner's registered pose, and the 4x4 registers the
    points from the scanner's own frame, which puts the scanner where the header says. When
    they disagree, two cases are told apart:

    * the 4x4 is the identity: the writer stored the points already registered and only the
      header places the scanner. The points are kept as they are and the station's pose is the
      header's (when its axes form a rotation), so the scanner origin that denoising and fusion
      look along is right;
    * otherwise the points are registered with the 4x4 (the points are in the scanner's frame,
      so the 4x4 is what is consistent with them) and the scanner stands at its translation.

    The points are always registered with the 4x4. Returns ``(origin (3,), station pose (4, 4),
    warning or None)``.
    """
    translation, rotation = pose[:3, 3], pose[:3, :3]
    header_rotation = axis_rows.T                   # the axes are the rotation's columns
    moved = float(np.linalg.norm(position - translation))
    turned = float(np.abs(header_rotation - rotation).max())
    if moved <= POSITION_TOLERANCE and turned <= AXES_TOLERANCE:
        return position, pose, None
    name = Path(path).name
    identity = np.abs(pose - np.eye(4)).max() <= 1e-6
    if identity:
        station_pose = np.eye(4)
        station_pose[:3, 3] = position
        is_rotation = (np.abs(header_rotation @ header_rotation.T - np.eye(3)).max() <= 1e-4
                       and np.linalg.det(header_rotation) > 0)
        if is_rotation:
            station_pose[:3, :3] = header_rotation
        axes_note = "" if is_rotation or turned <= AXES_TOLERANCE else (
            "; its axes are not a rotation, so the station keeps the identity's")
        return position, station_pose, (
            f"{name}, station {station} (line {first_line + 2}): the 4x4 transform is the identity "
            f"but the header puts the scanner at {np.round(position, 4).tolist()}: the points are "
            f"read as already registered, with the scanner where the header says{axes_note}")
    return translation.copy(), pose, (
        f"{name}, station {station} (line {first_line + 2}): the header's scanner position "
        f"{np.round(position, 4).tolist()} and axes disagree with the 4x4 transform (by "
        f"{moved:.4g} m and {turned:.3g} in the axes): the points are registered with the 4x4 "
        f"and the scanner is put where it puts the scanner's own origin, "
        f"{np.round(translation, 4).tolist()}")


def read_ptx(path, *, progress=None) -> ScanSet:
    """Read every station of a PTX file.

    Parameters
    ----------
    path : str or Path
    progress : callable(fraction: float, message: str), optional
        See :mod:`addon.core.progress`.

    Returns
    -------
    ScanSet
        ``positions`` (n, 3) float64 in the common frame; ``intensity`` (n,) float32 0..1;
        ``colors`` (n, 3) uint8 when every station has RGB; one :class:`Scan` per station with
        ``grid_shape = (rows, columns)`` and ``grid_index`` (k,) int64 ``row * columns + column``.
        ``metadata["scanner_axes"]`` keeps each station's header axes.

    Raises
    ------
    ScanFormatError
        Empty or binary file, truncated station, wrong value counts, non-numeric tokens, NaN.
    """
    path = str(path)
    return _read_stations(path, progress)


def stream_ptx(path, emit, *, progress=None):
    """Read a PTX file block by block, never a whole station: ``emit(chunk)`` gets ScanSets of
    one station's returns from one parse block each, registered, with their Scan (pose, origin,
    grid shape, grid indices; a station continues over chunks) and raw intensity. Returns the raw intensities'
    ``(shift, scale)`` (see :func:`stream_pts`), or None. Raises what :func:`read_ptx` raises.
    """
    ranges = IntensityRange()
    _read_stations(str(path), progress, emit, ranges)
    return ranges.transform()


class _StationEmitter:
    """Sink that registers each parsed block of a station and hands its returns on as a chunk."""

    def __init__(self, path, station, n_rows, n_cols, pose, name, origin, emit, ranges,
                 station_pose=None, warning=None):
        self.path, self.station, self.n_rows, self.n_cols = path, station, n_rows, n_cols
        self.pose = np.ascontiguousarray(pose, dtype=np.float64)
        self.station_pose = self.pose if station_pose is None else station_pose
        self.name, self.origin, self.emit, self.ranges = name, np.asarray(origin, float), emit, ranges
        self.warning = warning          # said with the station's first chunk
        self.count = 0

    def __call__(self, block, row0, n_values):
        if n_values not in (3, 4, 6, 7):
            raise ScanFormatError(self.path, f"station {self.station}: point lines have {n_values} "
                                  f"values; expected x y z [intensity] [r g b]")
        k = len(block)
        has_intensity, has_rgb = n_values in (4, 7), n_values in (6, 7)
        arrays = (np.empty((k, 3), np.float64), np.empty(k, np.int64),
                  np.empty(k if has_intensity else 0, np.float32), np.empty((k if has_rgb else 0, 3), np.uint8))
        m = _station_rows(block, row0, max(self.n_rows, 1), self.n_cols, self.pose, n_values, *arrays, 0)
        if m < 0:
            raise ScanFormatError(self.path, f"station {self.station}: RGB values must lie in 0..255")
        positions, grid_index, intensity, colors = (a[:m] for a in arrays)
        if has_intensity:
            self.ranges.add(intensity)
        metadata = {"format": "PTX"}
        if self.warning:
            metadata["warnings"], self.warning = [self.warning], None
        self.emit(ScanSet(positions, colors if has_rgb else None, intensity if has_intensity else None,
                          None, [Scan(self.name, self.station_pose, self.origin, 0, m,
                                      (self.n_rows, self.n_cols), grid_index)], self.path, metadata))
        self.count = row0 + k


def _read_stations(path, progress=None, emit=None, ranges=None):
    """:func:`read_ptx`, or with ``emit`` :func:`stream_ptx` (returns None then)."""
    positions, intensities, colors, scans, axes, warnings = [], [], [], [], [], []
    with NumericText(path, "PTX", progress=progress) as text:
        station = 0
        while True:
            header = _read_header(text, station)
            if header is None:
                break
            n_cols, n_rows, position, station_pose, axis_rows, pose, header_line, warning = header
            if warning:
                warnings.append(warning)
            n_cells = n_cols * n_rows
            name = f"{Path(path).stem}_{station}"
            station_sink = (_StationEmitter(path, station, n_rows, n_cols, pose, name, position, emit,
                                            ranges, station_pose, warning) if emit else
                            _StationSink(path, station, n_rows, n_cols, pose))
            _, n_values = text.read_rows(n_cells, 0, width=7, what=f"station {station} point",
                                         sink=station_sink)
            if station_sink.count < n_cells:
                raise ScanFormatError(path, f"station {station} is truncated: header (line {header_line}) "
                                      f"says {n_cols} x {n_rows} = {n_cells} points, found "
                                      f"{station_sink.count}", line=text.line)
            if emit:
                station += 1
                continue
            registered, grid_index, intensity, rgb = station_sink.joined(n_values)
            start = sum(len(p) for p in positions)
            positions.append(registered)
            intensities.append(intensity)
            colors.append(rgb)
            scans.append(Scan(name, station_pose, position, start,
                              start + len(registered), (n_rows, n_cols), grid_index))
            axes.append(axis_rows)
            station += 1
    if not scans and not (emit and station):
        raise ScanFormatError(path, "empty file: no PTX station found")
    if emit:
        return None
    # One station (the usual PTX) is taken as it is, without a copy.
    join = lambda parts: parts[0] if len(parts) == 1 else np.concatenate(parts)  # noqa: E731
    all_positions = join(positions)
    metadata = {"format": "PTX", "scanner_axes": axes}
    if warnings:
        metadata["warnings"] = warnings
    intensity = None
    if all(i is not None for i in intensities):
        intensity, metadata["intensity_encoding"] = _intensity_to_unit(join(intensities),
                                                                       inplace=True)
    color = None
    if all(c is not None for c in colors):
        color = join(colors).astype(np.uint8, copy=False)
    scan_set = ScanSet(all_positions, color, intensity, None, scans, path, metadata)
    scan_set.validate()
    return scan_set


def _write_rows(out, values: np.ndarray, decimals, block=200_000):
    """Write rows of ``values`` to the binary file ``out``, column j with ``decimals[j]``
    digits (``%.6f`` / ``%d`` style), one block at a time through the numba formatter."""
    for start in range(0, len(values), block):
        out.write(format_rows(values[start:start + block], decimals))


def write_ptx(path, scan_set: ScanSet) -> None:
    """Write a scan set as PTX, one station per :class:`Scan`.

    Points are written in each station's local frame (inverse of ``Scan.pose``); the header holds
    the origin, the pose's axes and the 4x4 in Leica's row-vector layout. Cells without a point
    are written ``0 0 0 0.500000 0 0 0`` (or ``0 0 0 0.500000`` without colour). Intensity is
    written as 0..1 (0.5 when the scan set has none); RGB only when ``colors`` is set.
    A station without a grid is written as one column of ``n`` rows.

    Parameters
    ----------
    path : str or Path
    scan_set : ScanSet
        Not modified.

    Raises
    ------
    ValueError
        A station's grid indices are out of range or repeated.
    """
    path = str(path)
    scan_set.validate()
    scans = scan_set.scans or [Scan("scan", np.eye(4), np.zeros(3), 0, scan_set.n_points)]
    has_rgb = scan_set.colors is not None
    n_values = 7 if has_rgb else 4
    decimals = (6, 6, 6, 6, 0, 0, 0) if has_rgb else (6, 6, 6, 6)
    with atomic_open(path, "wb") as out:
        for scan in scans:
            sl = scan.slice
            if scan.grid_shape is not None and scan.grid_index is not None:
                n_rows, n_cols = (int(v) for v in scan.grid_shape)
                cells = np.asarray(scan.grid_index, dtype=np.int64)
            else:
                n_rows, n_cols = scan.n_points, 1
                cells = np.arange(scan.n_points, dtype=np.int64)
            n_cells = n_rows * n_cols
            if len(cells) and (cells.min() < 0 or cells.max() >= n_cells):
                raise ValueError(f"{path}: station {scan.name!r} has grid indices outside "
                                 f"{n_rows} x {n_cols}")
            if len(np.unique(cells)) != len(cells):
                raise ValueError(f"{path}: station {scan.name!r} has two points in one grid cell")
            pose = np.asarray(scan.pose, dtype=np.float64)
            inverse = np.linalg.inv(pose)
            local = scan_set.positions[sl] @ inverse[:3, :3].T + inverse[:3, 3]
            # Line k holds cell (row, column) = (k % rows, k // rows).
            row, column = np.divmod(cells, n_cols)
            line = column * n_rows + row
            table = np.zeros((n_cells, n_values), np.float64)
            table[:, 3] = 0.5
            table[line, :3] = local
            if scan_set.intensity is not None:
                table[line, 3] = scan_set.intensity[sl]
            if has_rgb:
                table[line, 4:7] = scan_set.colors[sl]
            # A real point at exactly (0, 0, 0) would read back as missing: nudge it.
            at_zero = np.flatnonzero(~np.any(table[line, :3] != 0.0, axis=1))
            table[line[at_zero], 0] = 1e-6
            out.write(_station_header(scan, n_rows, n_cols))
            _write_rows(out, table, decimals)


def _station_header(scan: Scan, n_rows: int, n_cols: int) -> bytes:
    """The 10 header lines of one station (origin, axes, the 4x4 in row-vector layout)."""
    pose = np.asarray(scan.pose, dtype=np.float64)
    origin = np.asarray(scan.origin, dtype=np.float64)
    header = [f"{n_cols}", f"{n_rows}", "%.6f %.6f %.6f" % tuple(origin)]
    header += ["%.9f %.9f %.9f" % tuple(axis) for axis in pose[:3, :3].T]
    header += ["%.9f %.9f %.9f %.9f" % tuple(row) for row in pose.T]
    return ("\n".join(header) + "\n").encode("ascii")


def write_ptx_chunks(path, chunks) -> int:
    """Write PTX from ScanSet chunks, never holding more than one (a scan too large for memory,
    e.g. :func:`addon.core.tiles.stream_demo` at 100 M points).

    Every chunk's scans need ``grid_shape`` and ``grid_index``; a station's chunks come one
    after another, in column order (each chunk's columns after the previous chunk's), as a
    scanner and :func:`~addon.core.tiles.stream_demo` produce them. Cells without a point are
    written as :func:`write_ptx` writes them, intensity as 0..1, RGB when the first chunk has
    colours. Returns the number of points written.

    Raises ValueError for a chunk without a grid or out of column order (the file is not
    left half-written: it is renamed into place only when complete).
    """
    path = str(path)
    state = {"scan": None, "next": 0, "rgb": None, "points": 0}

    def finish(out):
        scan = state["scan"]
        if scan is not None:
            n_rows, n_cols = scan.grid_shape
            write_columns(out, scan, state["next"], n_cols, np.zeros((0, 3)), np.zeros(0, np.int64),
                          None, None)

    def write_columns(out, scan, c0, c1, local, cells, intensity, colors):
        n_rows, n_cols = (int(v) for v in scan.grid_shape)
        if c1 <= c0:
            return
        width = 7 if state["rgb"] else 4
        table = np.zeros(((c1 - c0) * n_rows, width), np.float64)
        table[:, 3] = 0.5
        row, column = np.divmod(cells, n_cols)
        line = (column - c0) * n_rows + row
        table[line, :3] = local
        if intensity is not None:
            table[line, 3] = intensity
        if state["rgb"]:
            table[line, 4:7] = colors
        # a real point at exactly (0, 0, 0) would read back as missing: nudge it (as write_ptx)
        at_zero = np.flatnonzero(~np.any(table[line, :3] != 0.0, axis=1))
        table[line[at_zero], 0] = 1e-6
        _write_rows(out, table, (6, 6, 6, 6, 0, 0, 0) if state["rgb"] else (6, 6, 6, 6))

    with atomic_open(path, "wb") as out:
        for chunk in chunks:
            if state["rgb"] is None:
                state["rgb"] = chunk.colors is not None
            for scan in chunk.scans:
                if scan.grid_shape is None or scan.grid_index is None:
                    raise ValueError(f"{path}: station {scan.name!r} has no grid; PTX needs one")
                if state["scan"] is None or scan.name != state["scan"].name:
                    finish(out)
                    state["scan"], state["next"] = scan, 0
                    out.write(_station_header(scan, *(int(v) for v in scan.grid_shape)))
                n_rows, n_cols = (int(v) for v in scan.grid_shape)
                cells = np.asarray(scan.grid_index, np.int64)
                if len(cells) == 0:
                    continue
                column = cells % n_cols
                if column.min() < state["next"]:
                    raise ValueError(f"{path}: station {scan.name!r}: chunks out of column order")
                sl = scan.slice
                inverse = np.linalg.inv(np.asarray(scan.pose, np.float64))
                local = chunk.positions[sl] @ inverse[:3, :3].T + inverse[:3, 3]
                c1 = int(column.max()) + 1
                write_columns(out, scan, state["next"], c1, local, cells,
                              None if chunk.intensity is None else chunk.intensity[sl],
                              None if chunk.colors is None else chunk.colors[sl])
                state["next"] = c1
                state["points"] += len(cells)
        finish(out)
    return state["points"]
