"""Plain ASCII point tables: XYZ, TXT, CSV, with the delimiter and column layout detected.

Detection looks at the first lines: leading ``#``/``//`` comments are skipped; a first line with
non-numeric tokens is a header whose names give the layout (``x y z``, ``r g b`` / ``red``,
``intensity`` / ``i``, ``nx ny nz`` ...). Without a header the column count decides:
3 ``x y z``; 4 ``x y z i``; 6 ``x y z r g b`` when columns 4-6 are integers 0..255, else
``x y z nx ny nz``; 7 ``x y z i r g b`` (or ``x y z r g b i``); 9 and 10 likewise with normals.
A ``;``-separated file whose values hold commas is read with a decimal comma.
``columns=`` overrides the layout (e.g. ``"x y z _ r g b"``, ``_`` skips a column) and
``delimiter=`` the delimiter (``";"`` with ``decimal_comma``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numba import njit

from ..core.scanset import Scan, ScanSet
from .errors import ScanFormatError
from .ptx import IntensityRange, _intensity_to_unit
from .text import NumericText, _looks_binary

ROLES = ("x", "y", "z", "r", "g", "b", "i", "nx", "ny", "nz", "_")

#: Header names (lower case, without punctuation) -> role.
HEADER_NAMES = {
    "x": "x", "y": "y", "z": "z", "px": "x", "py": "y", "pz": "z",
    "r": "r", "g": "g", "b": "b", "red": "r", "green": "g", "blue": "b",
    "i": "i", "intensity": "i", "scalarintensity": "i", "reflectance": "i", "inten": "i",
    "nx": "nx", "ny": "ny", "nz": "nz", "normalx": "nx", "normaly": "ny", "normalz": "nz",
}

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _split(line, delimiter, decimal_comma):
    if decimal_comma:
        line = line.replace(",", ".")
    if delimiter and delimiter.strip():
        return [t.strip() for t in line.split(delimiter) if t.strip()]
    return [t for t in re.split(r"[\s,;]+", line.strip()) if t]


def _detect_layout(path, sample):
    """Roles from the column count and the values of the sample rows (k, n)."""
    n = sample.shape[1]

    def is_byte(cols):
        v = sample[:, cols]
        return bool(np.all((v == np.round(v)) & (v >= 0) & (v <= 255)))

    def is_unit(cols):
        v = sample[:, cols]
        return bool(np.all(np.abs(np.linalg.norm(v, axis=1) - 1.0) < 1e-2))

    xyz = ["x", "y", "z"]
    if n == 3:
        return xyz
    if n == 4:
        return xyz + ["i"]
    if n == 6:
        return xyz + (["r", "g", "b"] if is_byte([3, 4, 5]) and not is_unit([3, 4, 5]) else ["nx", "ny", "nz"])
    if n == 7:
        if is_byte([4, 5, 6]):
            return xyz + ["i", "r", "g", "b"]
        if is_byte([3, 4, 5]):
            return xyz + ["r", "g", "b", "i"]
        return xyz + ["i", "_", "_", "_"]
    if n == 9:
        if is_byte([3, 4, 5]):
            return xyz + ["r", "g", "b", "nx", "ny", "nz"]
        return xyz + ["nx", "ny", "nz", "r", "g", "b"]
    if n == 10:
        if is_byte([4, 5, 6]):
            return xyz + ["i", "r", "g", "b", "nx", "ny", "nz"]
        return xyz + ["r", "g", "b", "i", "nx", "ny", "nz"] if is_byte([3, 4, 5]) else \
            xyz + ["nx", "ny", "nz", "i", "r", "g", "b"]
    if n < 3:
        raise ScanFormatError(path, f"lines have {n} values; at least x y z are needed")
    return xyz + ["_"] * (n - 3)


def _parse_columns(path, columns, n):
    roles = columns.replace(",", " ").split() if isinstance(columns, str) else list(columns)
    roles = [r.lower() for r in roles]
    bad = [r for r in roles if r not in ROLES]
    if bad:
        raise ScanFormatError(path, f"unknown column role(s) {bad}; use {' '.join(ROLES)}")
    if len(roles) != n:
        raise ScanFormatError(path, f"columns= names {len(roles)} columns, the file has {n}")
    return roles


def read_xyz(path, *, columns=None, delimiter=None, decimal_comma=None,
             progress=None) -> ScanSet:
    """Read an ASCII point table.

    Parameters
    ----------
    path : str or Path
    columns : str or list of str, optional
        One role per column: ``x y z r g b i nx ny nz`` or ``_`` to skip.
    delimiter : str, optional
        Column delimiter (default: detected; whitespace, ``,``, ``;`` and tab all work).
    decimal_comma : bool, optional
        Read ``,`` as the decimal mark (default: detected for ``;``-separated files).

    Returns
    -------
    ScanSet
        One identity-pose :class:`Scan`; ``metadata["columns"]`` is the layout used.

    Raises
    ------
    ScanFormatError
        Empty/binary file, fewer than 3 columns, inconsistent column counts, non-numeric values.
    """
    return _read_table(str(path), columns, delimiter, decimal_comma, progress)


def stream_xyz(path, emit, *, columns=None, delimiter=None, decimal_comma=None, progress=None):
    """Read an ASCII point table block by block, never whole: ``emit(chunk)`` gets ScanSets of
    one parse block each (one identity-pose Scan, continued over chunks; raw intensity).
    Returns the raw intensities'
    ``(shift, scale)`` (see :func:`addon.formats.pts.stream_pts`), or None. Options and
    errors as :func:`read_xyz`.
    """
    ranges = IntensityRange()
    _read_table(str(path), columns, delimiter, decimal_comma, progress, emit, ranges)
    return ranges.transform()


class _Emitter:
    """Sink that hands each parsed block on as a ScanSet chunk (checks and messages :class:`_Sink`'s)."""

    def __init__(self, path, name, emit, ranges, layout):
        self.path, self.name, self.emit, self.ranges, self.layout = path, name, emit, ranges, layout
        self.count = 0

    def __call__(self, block, row0, n_values):
        sink = _Sink(self.path, len(block), *self.layout)
        sink(block, 0, n_values)
        if sink.intensity is not None:
            self.ranges.add(sink.intensity)
        self.emit(ScanSet(sink.positions, sink.colors, sink.intensity, sink.normals,
                          [Scan(self.name, np.eye(4), np.zeros(3), 0, len(block))], self.path,
                          {"format": "XYZ"}))
        self.count = row0 + len(block)


def _read_table(path, columns, delimiter, decimal_comma, progress, emit=None, ranges=None):
    """:func:`read_xyz`, or with ``emit`` :func:`stream_xyz` (returns None then)."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    if not head.strip():
        raise ScanFormatError(path, "empty file: no points")
    if _looks_binary(head[:4096]):
        raise ScanFormatError(path, "this is a binary file, not an ASCII point table")
    bom = 3 if head.startswith(b"\xef\xbb\xbf") else 0
    text_lines = head[bom:].decode("latin-1").splitlines(True)
    if len(head) == 1 << 16 and len(text_lines) > 1:
        text_lines = text_lines[:-1]  # the last line may be cut
    skip_bytes = bom
    skip_lines = 0
    header_names = None
    data_lines = []
    for raw in text_lines:
        line = raw.strip()
        if not data_lines and header_names is None and (not line or line.startswith(("#", "//"))):
            skip_bytes += len(raw.encode("latin-1"))
            skip_lines += 1
            continue
        if not line:
            continue
        data_lines.append(line)
        if len(data_lines) >= 50:
            break
    if not data_lines:
        raise ScanFormatError(path, "no data lines")
    first = data_lines[0]
    if decimal_comma is None:
        # Skip a possible header line: it may hold neither.
        body = data_lines[1:] if len(data_lines) > 1 and not _NUMBER.match(
            re.split(r"[\s;]+", data_lines[0].strip())[0].replace(",", ".")) else data_lines
        decimal_comma = (delimiter in (None, ";") and all(";" in ln for ln in body)
                         and any("," in ln for ln in body))
    if delimiter is None:
        delimiter = ";" if decimal_comma else None
    tokens = _split(first, delimiter, decimal_comma)
    if not all(_NUMBER.match(t) for t in tokens):
        header_names = tokens
        skip_bytes += len(text_lines[skip_lines].encode("latin-1"))
        skip_lines += 1
        data_lines = data_lines[1:]
        if not data_lines:
            raise ScanFormatError(path, "only a header line, no points")
    sample_rows = []
    for k, line in enumerate(data_lines):
        values = _split(line, delimiter, decimal_comma)
        if not all(_NUMBER.match(t) for t in values):
            break  # the full parser reports it with the line number
        sample_rows.append([float(v) for v in values])
    n_cols = len(_split(data_lines[0], delimiter, decimal_comma))
    if columns is not None:
        roles = _parse_columns(path, columns, n_cols)
    elif header_names is not None:
        if len(header_names) != n_cols:
            raise ScanFormatError(path, f"the header names {len(header_names)} columns, the data has "
                                  f"{n_cols}", line=skip_lines)
        roles = [HEADER_NAMES.get(re.sub(r"[^a-z]", "", h.lower()), "_") for h in header_names]
        if not {"x", "y", "z"} <= set(roles):
            roles = _detect_layout(path, np.array(sample_rows or [[0.0] * n_cols]))
    else:
        same = [r for r in sample_rows if len(r) == n_cols]
        roles = _detect_layout(path, np.array(same or [[0.0] * n_cols]))
    if n_cols < 3:
        raise ScanFormatError(path, f"lines have {n_cols} values; at least x y z are needed")
    where = {role: k for k, role in enumerate(roles) if role != "_"}
    for axis in "xyz":
        if axis not in where:
            raise ScanFormatError(path, f"no {axis} column in layout {' '.join(roles)}")
    has_rgb = all(c in where for c in "rgb")
    has_i = "i" in where
    has_n = all(c in where for c in ("nx", "ny", "nz"))
    size = Path(path).stat().st_size
    layout = (where, has_rgb, has_i, has_n)
    sink = (_Emitter(path, Path(path).stem, emit, ranges, layout) if emit else
            _Sink(path, max(1024, size // 30), *layout))
    with NumericText(path, "XYZ", start=skip_bytes, first_line=skip_lines,
                     decimal_comma=decimal_comma, progress=progress) as text:
        text.read_rows(-1, n_cols, sink=sink)
    n = sink.count
    if n == 0:
        raise ScanFormatError(path, "no points")
    if emit:
        return None
    metadata = {"format": "XYZ", "columns": roles, "decimal_comma": bool(decimal_comma)}
    intensity = None
    if has_i:
        intensity, metadata["intensity_encoding"] = _intensity_to_unit(sink.intensity[:n])
    scan = Scan(Path(path).stem, np.eye(4), np.zeros(3), 0, n)
    scan_set = ScanSet(sink.positions[:n], None if not has_rgb else sink.colors[:n], intensity,
                       None if not has_n else sink.normals[:n], [scan], path, metadata)
    scan_set.validate()
    return scan_set


#: Column roles a parsed block is stored by, in the order of :func:`_store_rows`'s ``cols``.
_STORED = ("x", "y", "z", "r", "g", "b", "i", "nx", "ny", "nz")

_NO_BYTES = np.empty((0, 3), np.uint8)
_NO_FLOATS = np.empty(0, np.float32)
_NO_NORMALS = np.empty((0, 3), np.float32)


@njit(cache=True, nogil=True)
def _store_rows(block, row0, cols, positions, colors, intensity, normals):
    """Copy the rows of one parsed block (k, w) into the final arrays from row ``row0`` on.

    ``cols`` (10,) int64 holds the block column of x y z r g b i nx ny nz, -1 when absent.
    RGB in 0..1 with a fraction somewhere in the block is scaled to 0..255 (as floats from
    CloudCompare's exports), then rounded. The parser already rejected non-finite values.
    Returns 0, or 1 when RGB leaves 0..255 (nothing is stored then).
    """
    n = block.shape[0]
    scale = 1.0
    if cols[3] >= 0:
        lo, hi = 0.0, 0.0
        top = -np.inf
        whole = True
        for i in range(n):
            for k in range(3):
                v = block[i, cols[3 + k]]
                lo = min(lo, v)
                hi = max(hi, v)
                top = max(top, v)
                if v != np.rint(v):
                    whole = False
        if n and top <= 1.0 and not whole:
            scale = 255.0
        if lo * scale < 0.0 or hi * scale > 255.0:
            return 1
    for i in range(n):
        r = row0 + i
        for k in range(3):
            positions[r, k] = block[i, cols[k]]
        if cols[3] >= 0:
            for k in range(3):
                colors[r, k] = np.uint8(np.rint(block[i, cols[3 + k]] * scale))
        if cols[6] >= 0:
            intensity[r] = block[i, cols[6]]
        if cols[7] >= 0:
            for k in range(3):
                normals[r, k] = block[i, cols[7 + k]]
    return 0


class _Sink:
    """Growing final arrays filled from parsed blocks by column role."""

    def __init__(self, path, capacity, where, has_rgb, has_i, has_n):
        self.path, self.where = path, where
        self.has_rgb, self.has_i, self.has_n = has_rgb, has_i, has_n
        self.capacity = capacity
        self.positions = np.empty((capacity, 3), np.float64)
        self.colors = np.empty((capacity, 3), np.uint8) if has_rgb else None
        self.intensity = np.empty(capacity, np.float32) if has_i else None
        self.normals = np.empty((capacity, 3), np.float32) if has_n else None
        present = {"x", "y", "z"} | (set("rgb") if has_rgb else set()) | ({"i"} if has_i else set()) \
            | ({"nx", "ny", "nz"} if has_n else set())
        self.cols = np.array([where[role] if role in present else -1 for role in _STORED], np.int64)
        self.count = 0

    def _grow(self, need):
        if need <= self.capacity:
            return
        self.capacity = max(need, int(self.capacity * 1.5))
        for name in ("positions", "colors", "intensity", "normals"):
            a = getattr(self, name)
            if a is not None:
                setattr(self, name, np.resize(a, (self.capacity,) + a.shape[1:]))

    def __call__(self, block, row0, n_values):
        k = len(block)
        self._grow(row0 + k)
        pick = lambda a, empty: empty if a is None else a  # noqa: E731
        if _store_rows(block, row0, self.cols, self.positions, pick(self.colors, _NO_BYTES),
                       pick(self.intensity, _NO_FLOATS), pick(self.normals, _NO_NORMALS)):
            raise ScanFormatError(self.path, "RGB values must lie in 0..255")
        self.count = row0 + k
