"""Leica PTS: unstructured ASCII points, ``x y z [intensity] [r g b]``, one or more blocks.

Each block starts with a line holding its point count, then that many point lines. Intensity is
Leica's -2048..2047 (other writers use 0..1 or 0..255; the range decides, see
:func:`addon.formats.ptx._intensity_to_unit`). A file without count lines (first line already has
3+ values) is read to its end as one block. Leading ``#`` or ``//`` comment lines (CloudCompare's
``//X Y Z R G B``) are skipped. Every block becomes one :class:`Scan` with identity
pose (PTS is already registered).

Parsing goes through :class:`addon.formats.text.NumericText`: the count line lets us preallocate
the final arrays, and each parsed chunk is converted into them at once, so peak memory stays
close to the arrays themselves.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from ..core.scanset import Scan, ScanSet
from .atomic import atomic_open
from .errors import ScanFormatError
from .ptx import IntensityRange, _intensity_to_unit, _write_rows
from .text import NumericText

#: Shortest possible point line, ``0 0 0\n``: bounds what a header count can claim.
MIN_LINE_BYTES = 6


_NO_FLOATS = np.empty(0, np.float32)
_NO_BYTES = np.empty((0, 3), np.uint8)


@njit(cache=True, nogil=True)
def _store_block(block, row0, positions, intensity, colors, has_intensity, has_colors):
    """Copy parsed rows into the final arrays; returns the first row with bad RGB, or -1."""
    n_values = block.shape[1]
    for i in range(block.shape[0]):
        r = row0 + i
        positions[r, 0] = block[i, 0]
        positions[r, 1] = block[i, 1]
        positions[r, 2] = block[i, 2]
        if has_intensity:
            intensity[r] = block[i, 3]
        if has_colors:
            for k in range(3):
                v = block[i, n_values - 3 + k]
                if v < 0.0 or v > 255.0 or v != np.floor(v):
                    return r
                colors[r, k] = np.uint8(v)
    return -1


class _Columns:
    """Final arrays of one block, filled chunk by chunk from the parser's (k, w) blocks."""

    def __init__(self, path, capacity, base=0):
        self.path = path
        self.base = base            # the file's row of this object's row 0 (a streamed block's first)
        self.capacity = capacity
        self.n_values = None
        self.positions = np.empty((capacity, 3), np.float64)
        self.intensity = None
        self.colors = None
        self.count = 0

    def grow(self, need):
        if need <= self.capacity:
            return
        self.capacity = max(need, int(self.capacity * 1.5) + 1024)
        self.positions = np.resize(self.positions, (self.capacity, 3))
        if self.intensity is not None:
            self.intensity = np.resize(self.intensity, self.capacity)
        if self.colors is not None:
            self.colors = np.resize(self.colors, (self.capacity, 3))

    def __call__(self, block, row0, n_values):
        if self.n_values is None:
            if n_values not in (3, 4, 6, 7):
                raise ScanFormatError(self.path, f"point lines have {n_values} values; expected "
                                      f"x y z [intensity] [r g b]")
            self.n_values = n_values
            if n_values in (4, 7):
                self.intensity = np.empty(self.capacity, np.float32)
            if n_values in (6, 7):
                self.colors = np.empty((self.capacity, 3), np.uint8)
        k = len(block)
        row0 -= self.base
        self.grow(row0 + k)
        # The parser only returns finite values, so one copy pass is all that is left.
        bad = _store_block(block, row0, self.positions,
                           self.intensity if self.intensity is not None else _NO_FLOATS,
                           self.colors if self.colors is not None else _NO_BYTES,
                           self.intensity is not None, self.colors is not None)
        if bad >= 0:
            raise ScanFormatError(self.path, f"RGB values must be integers in 0..255 (point {bad + self.base})")
        self.count = row0 + k

    def trimmed(self):
        n = self.count
        pick = lambda a: None if a is None else a[:n]  # noqa: E731
        return self.positions[:n], pick(self.intensity), pick(self.colors)


def _read_blocks(path, progress=None, emit=None, ranges=None):
    """The blocks of a PTS file: a list of (positions, raw intensity or None, colors or None),
    one per count line, or with ``emit`` their point counts, each parsed block handed to
    ``emit`` as a ScanSet chunk instead (see :func:`stream_pts`)."""
    parts = []
    stem = Path(path).stem
    with NumericText(path, "PTS", progress=progress) as text:
        if text.at_end():
            raise ScanFormatError(path, "empty file: no PTS points")
        last_count = None
        text.skip_comment_lines()
        while not text.at_end():
            count_line = text.line + 1
            first = text.read_line(0, what="count")
            if len(first) == 1:
                count = first[0]
                if count != int(count) or count < 0:
                    raise ScanFormatError(path, f"the point count must be a non-negative integer, got "
                                          f"{count:g}", line=count_line)
                count = int(count)
                if count > text.size:
                    raise ScanFormatError(path, f"header says {count} points, more than a "
                                          f"{text.size}-byte file can hold", line=count_line)
                last_count = (count_line, count)
                # Trust the count only as far as the file size allows (a bogus header must not
                # allocate gigabytes); the arrays grow if lines are shorter than expected.
                columns = (_Emitter(path, emit, _block_name(stem, len(parts)), ranges) if emit else
                           _Columns(path, min(count, text.size // MIN_LINE_BYTES + 1)))
                text.read_rows(count, 0, width=7, sink=columns)
                if columns.count < count:
                    raise ScanFormatError(path, f"truncated: the count on line {count_line} says {count} "
                                          f"points, the file ends after {columns.count}", line=text.line)
            else:
                if parts:
                    raise ScanFormatError(path, f"the count on line {last_count[0]} says "
                                          f"{last_count[1]} points, but more point lines follow",
                                          line=count_line)
                # No count line: the first point is already parsed, the rest go to the end.
                columns = (_Emitter(path, emit, stem, ranges) if emit else
                           _Columns(path, max(1024, text.size // 40)))
                columns(first[None, :], 0, len(first))
                remaining = _Shifted(columns, 1)
                text.read_rows(-1, len(first), width=7, sink=remaining)
            parts.append(columns.count if emit else columns.trimmed())
    return parts


def _block_name(stem, k):
    return stem if k == 0 else f"{stem}_{k}"


class _Emitter:
    """Sink that hands each parsed block on as a ScanSet chunk (raw intensity) instead of
    collecting it; the checks and messages are :class:`_Columns`' own."""

    def __init__(self, path, emit, name, ranges):
        self.path, self.emit, self.name, self.ranges = path, emit, name, ranges
        self.count = 0

    def __call__(self, block, row0, n_values):
        columns = _Columns(self.path, len(block), base=row0)
        columns(block, row0, n_values)
        positions, intensity, colors = columns.trimmed()
        if intensity is not None:
            self.ranges.add(intensity)
        self.emit(ScanSet(positions, colors, intensity, None,
                          [Scan(self.name, np.eye(4), np.zeros(3), 0, len(positions))], self.path,
                          {"format": "PTS"}))
        self.count = row0 + len(block)


def stream_pts(path, emit, *, progress=None):
    """Read a PTS file block by block, never whole: ``emit(chunk)`` gets ScanSets of at most a
    parse block of points each (one identity-pose Scan per count-line block, continued over
    chunks), with the raw intensity of the file. Returns ``(shift, scale)``: ``clip((raw + shift) * scale, 0, 1)`` is the
    intensity :func:`read_pts` gives (None without intensity). Raises what :func:`read_pts` raises.
    """
    ranges = IntensityRange()
    _read_blocks(str(path), progress, emit, ranges)
    return ranges.transform()


def read_pts(path, *, progress=None) -> ScanSet:
    """Read a PTS file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ScanSet
        ``positions`` (n, 3) float64, ``intensity`` (n,) float32 0..1 if the file has it,
        ``colors`` (n, 3) uint8 if it has RGB, one identity-pose :class:`Scan` per block.

    Raises
    ------
    ScanFormatError
        Empty or binary file, a count that disagrees with the data, truncation, a wrong number of
        values on a line, non-numeric tokens, NaN/inf, RGB outside 0..255.
    """
    path = str(path)
    parts = _read_blocks(path, progress)
    positions = np.concatenate([p[0] for p in parts]) if len(parts) > 1 else parts[0][0]
    intensity = colors = None
    metadata = {"format": "PTS"}
    if all(p[1] is not None for p in parts):
        raw = np.concatenate([p[1] for p in parts]) if len(parts) > 1 else parts[0][1]
        intensity, metadata["intensity_encoding"] = _intensity_to_unit(raw, inplace=True)
    if all(p[2] is not None for p in parts):
        colors = np.concatenate([p[2] for p in parts]) if len(parts) > 1 else parts[0][2]
    stem = Path(path).stem
    scans, cursor = [], 0
    for k, part in enumerate(parts):
        n = len(part[0])
        scans.append(Scan(f"{stem}_{k}" if len(parts) > 1 else stem, np.eye(4), np.zeros(3),
                          cursor, cursor + n))
        cursor += n
    scan_set = ScanSet(positions, colors, intensity, None, scans, path, metadata)
    scan_set.validate()
    return scan_set


class _Shifted:
    """Sink wrapper that offsets row numbers (the first row was parsed separately)."""

    def __init__(self, sink, shift):
        self.sink, self.shift = sink, shift

    def __call__(self, block, row0, n_values):
        self.sink(block, row0 + self.shift, n_values)


def write_pts(path, scan_set: ScanSet, offset=None) -> None:
    """Write a scan set as one PTS block: ``x y z intensity r g b`` (fields present only).

    Intensity is written in Leica's -2048..2047 integer convention, unless every value would
    be 0 or more (intensities all >= 0.5): then as 0..1 with 7 decimals, since a reader can
    only tell the conventions apart by their range. The file is written beside
    the target and renamed at the end, so a failure never leaves a half-written file.

    Parameters
    ----------
    path : str or Path
    scan_set : ScanSet
        Not modified. Positions are written with 6 decimals (1 micrometre).
    offset : (3,) float, optional
        Added to the positions before writing (float64), e.g. a Blender object's recentring offset.
    """
    path = str(path)
    positions = np.asarray(scan_set.positions, dtype=np.float64)
    if offset is not None:
        positions = positions + np.asarray(offset, dtype=np.float64)
    columns = [positions]
    decimals = [6, 6, 6]
    if scan_set.intensity is not None:
        unit = np.asarray(scan_set.intensity, np.float64)
        leica = np.clip(np.round(unit * 4095.0) - 2048.0, -2048, 2047)
        if len(leica) and leica.min() >= 0:
            # No value below 0 would read back as unsigned 0..4095 (or 0..255), halving every
            # intensity: no header says which convention a PTS uses, only the range does.
            # Written as 0..1 instead, the one range the readers cannot misjudge.
            columns.append(np.clip(unit, 0.0, 1.0)[:, None])
            decimals.append(7)
        else:
            columns.append(leica[:, None])
            decimals.append(0)
    if scan_set.colors is not None:
        columns.append(np.asarray(scan_set.colors, np.float64))
        decimals += [0, 0, 0]
    with atomic_open(path, "wb") as out:
        out.write(f"{len(positions)}\n".encode("ascii"))
        for start in range(0, len(positions), 1 << 20):
            block = np.hstack([c[start:start + (1 << 20)] for c in columns])
            _write_rows(out, block, decimals)
