"""PLY point clouds (ASCII, binary little and big endian) and Stanford ``.conf`` range-scan sets.

The ``vertex`` element gives the points: ``x y z``, colour (``red green blue`` or ``r g b`` /
``diffuse_*``), ``intensity`` (or ``scalar_intensity``) and normals ``nx ny nz``. A ``face``
element (``vertex_indices`` lists) makes the file a mesh: its polygons come back as triangles
(fanned from each polygon's first corner). Other elements are skipped, except the Stanford ``range_grid`` (one list of 0 or 1 vertex index per
range-image pixel, row-major with ``obj_info num_cols`` cells per row), which becomes the scan's
grid. Binary vertices are read in one ``np.fromfile`` with a structured dtype; list elements are
walked by a small numba kernel. ``comment crs_wkt <WKT>`` / ``comment crs_epsg <code>`` header
lines (which :func:`write_ply` writes for georeferenced scans) are read back into the metadata.

A Stanford ``.conf`` lists ``bmesh <file> tx ty tz qx qy qz qw`` per scan. As verified in
``shared/data/stanford-bunny-range/SOURCE.md``, the registration is
``p_common = R(q)^T p_scan + t``, so the pose rotation is ``R(q)^T``.

References: Greg Turk, "The PLY polygon file format" (1994); Turk & Levoy, "Zippered polygon
meshes from range images", SIGGRAPH 1994 (the ``.conf`` convention of the Stanford repository).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import njit

from ..core.rotation import quaternion_to_matrix, xyzw_to_wxyz
from ..core.scanset import Scan, ScanSet, concatenate
from . import georef
from .atomic import atomic_open
from .errors import ScanFormatError
from .ptx import _intensity_to_unit, check_finite
from .text import NumericText

#: PLY scalar type names -> numpy type codes (both the 1994 names and the sized ones).
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}

COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
INTENSITY_NAMES = ("intensity", "scalar_intensity", "scalar_Intensity", "reflectance")
NORMAL_NAMES = ("nx", "ny", "nz")
FACE_LIST_NAMES = ("vertex_indices", "vertex_index")
MAX_HEADER_BYTES = 1 << 20


class _Element:
    def __init__(self, name, count, line):
        self.name, self.count, self.line = name, count, line
        self.properties = []  # (name, type code) or (name, ("list", count code, item code))

    @property
    def has_lists(self):
        return any(isinstance(t, tuple) for _, t in self.properties)


def ply_has_faces(path) -> bool:
    """True when a PLY header declares a non-empty face element (a mesh, not a scan).

    Reads only the first 4 KiB; a file that is not PLY, or cannot be read, is not a mesh (the
    reader then reports what is wrong with it)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if not head.startswith(b"ply"):
        return False
    for line in head.split(b"end_header")[0].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return parts[2].isdigit() and int(parts[2]) > 0
    return False


def _read_header(path):
    """Parse the header. Returns (format, elements, obj_info dict, byte offset of the body, lines,
    {comment key: text} for ``comment crs_wkt`` / ``comment crs_epsg`` lines)."""
    with open(path, "rb") as f:
        head = f.read(MAX_HEADER_BYTES)
    if not head:
        raise ScanFormatError(path, "empty file: not a PLY")
    if not head.startswith(b"ply"):
        raise ScanFormatError(path, "not a PLY file (it must start with 'ply')", line=1)
    end = head.find(b"end_header")
    if end < 0:
        raise ScanFormatError(path, "PLY header has no 'end_header' line (truncated or not PLY)")
    stop = head.find(b"\n", end)
    if stop < 0:
        raise ScanFormatError(path, "the file ends right after 'end_header'")
    body = stop + 1
    lines = head[:body].decode("latin-1").splitlines()
    fmt = None
    elements = []
    obj_info = {}
    comments = {}
    for number, raw in enumerate(lines, 1):
        words = raw.split()
        if len(words) >= 3 and words[0] == "comment" and words[1] in ("crs_wkt", "crs_epsg"):
            comments[words[1]] = raw.split(None, 2)[2].strip()
        if not words or words[0] in ("ply", "comment", "end_header"):
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise ScanFormatError(path, f"unknown PLY format {raw.strip()!r}", line=number)
            fmt = words[1]
        elif key == "obj_info":
            if len(words) >= 3:
                obj_info[words[1]] = words[2]
        elif key == "element":
            # isdigit() alone also takes '³' and other Unicode digits that int() refuses
            if len(words) != 3 or not (words[2].isascii() and words[2].isdigit()):
                raise ScanFormatError(path, f"bad element line {raw.strip()!r}", line=number)
            elements.append(_Element(words[1], int(words[2]), number))
        elif key == "property":
            if not elements:
                raise ScanFormatError(path, "property before any element", line=number)
            if len(words) == 5 and words[1] == "list":
                for t in words[2:4]:
                    if t not in PLY_TYPES:
                        raise ScanFormatError(path, f"unknown property type {t!r} in {raw.strip()!r}",
                                              line=number)
                elements[-1].properties.append((words[4], ("list", PLY_TYPES[words[2]], PLY_TYPES[words[3]])))
            elif len(words) == 3:
                if words[1] not in PLY_TYPES:
                    raise ScanFormatError(path, f"unknown property type {words[1]!r} in "
                                          f"{raw.strip()!r}", line=number)
                elements[-1].properties.append((words[2], PLY_TYPES[words[1]]))
            else:
                raise ScanFormatError(path, f"bad property line {raw.strip()!r}", line=number)
        else:
            raise ScanFormatError(path, f"unknown header keyword {key!r}", line=number)
    if fmt is None:
        raise ScanFormatError(path, "PLY header has no 'format' line")
    return fmt, elements, obj_info, body, len(lines), comments


@njit(cache=True)
def _walk_binary(buf, pos, n_items, kinds, sizes, count_sizes, target, big_endian, n_record):
    """Step over ``n_items`` binary items of an element with list properties.

    kinds[j] is 0 for a scalar of ``sizes[j]`` bytes, 1 for a list whose count has
    ``count_sizes[j]`` bytes and whose items have ``sizes[j]`` bytes. For property ``target``
    (a list) the byte offset of its first item and its length are recorded per element item
    (``n_record`` = n_items then; 0 when nothing is recorded, so skipping costs no memory).
    Returns (end position or -1 if the buffer ends early, offsets (n_record,), lengths).
    """
    offsets = np.zeros(n_record, np.int64)
    lengths = np.zeros(n_record, np.int64)
    n = len(buf)
    for i in range(n_items):
        for j in range(len(kinds)):
            if kinds[j] == 0:
                pos += sizes[j]
                continue
            cs = count_sizes[j]
            if pos + cs > n:
                return -1, offsets, lengths
            count = 0
            for b in range(cs):
                byte = buf[pos + (b if big_endian else cs - 1 - b)]
                count = count * 256 + byte
            pos += cs
            if j == target:
                offsets[i] = pos
                lengths[i] = count
            pos += count * sizes[j]
        if pos > n:
            return -1, offsets, lengths
    return pos, offsets, lengths


@njit(cache=True)
def _walk_tokens(tokens, pos, n_items, kinds, target):
    """ASCII twin of :func:`_walk_binary` over a flat array of the element's tokens."""
    offsets = np.zeros(n_items, np.int64)
    lengths = np.zeros(n_items, np.int64)
    n = len(tokens)
    for i in range(n_items):
        for j in range(len(kinds)):
            if pos >= n:
                return -1, offsets, lengths
            if kinds[j] == 0:
                pos += 1
                continue
            count = int(tokens[pos])
            if count < 0 or count != tokens[pos]:
                return -2 - i, offsets, lengths
            pos += 1
            if j == target:
                offsets[i] = pos
                lengths[i] = count
            pos += count
        if pos > n:
            return -1, offsets, lengths
    return pos, offsets, lengths


def _scalar_dtype(element, endian):
    return np.dtype([(name, endian + code) for name, code in element.properties])


def _walk_layout(element):
    kinds = np.array([1 if isinstance(t, tuple) else 0 for _, t in element.properties], np.int64)
    sizes = np.array([np.dtype(t[2] if isinstance(t, tuple) else t).itemsize
                      for _, t in element.properties], np.int64)
    count_sizes = np.array([np.dtype(t[1]).itemsize if isinstance(t, tuple) else 0
                            for _, t in element.properties], np.int64)
    return kinds, sizes, count_sizes


def _pick(names, available):
    for group in names:
        if all(n in available for n in group):
            return group
    return None


def read_ply(path, *, pose=None, name=None, convert_units=True) -> ScanSet:
    """Read the vertices of a PLY file as one scan.

    Parameters
    ----------
    path : str or Path
    pose : (4, 4) float, optional
        Scan -> common frame; the positions are registered with it (identity by default).
    name : str, optional
        Station name (default: the file stem).
    convert_units : bool
        When a ``comment crs_wkt`` names feet, scale the coordinates to metres (as for LAS).

    Returns
    -------
    ScanSet
        One :class:`Scan`; ``grid_shape``/``grid_index`` set when the file has a Stanford
        ``range_grid``; ``colors`` (n, 3) uint8, ``intensity`` (n,) float32 0..1 and ``normals``
        (n, 3) float32 when the vertex element has them; ``triangles`` (m, 3) int32 when the file
        has faces. Other vertex properties are kept in ``metadata["extra"]`` (name -> (n,) array).

    Raises
    ------
    ScanFormatError
        Not PLY, unknown format or property type, no vertex element, counts that the body does not
        match (truncated), non-numeric or non-finite values.
    """
    path = str(path)
    fmt, elements, obj_info, body, header_lines, comments = _read_header(path)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise ScanFormatError(path, "PLY has no 'vertex' element")
    vertex = elements[names.index("vertex")]
    if vertex.has_lists:
        raise ScanFormatError(path, "list properties in the vertex element are not supported",
                              line=vertex.line)
    props = [p for p, _ in vertex.properties]
    for axis in "xyz":
        if axis not in props:
            raise ScanFormatError(path, f"vertex element has no '{axis}' property", line=vertex.line)
    grid_cells = None
    if fmt == "ascii":
        columns, grid_cells, faces = _read_ascii_body(path, elements, body, header_lines)
    else:
        columns, grid_cells, faces = _read_binary_body(path, elements, body, fmt)
    n = vertex.count
    triangles = None
    if faces is not None:
        triangles = _fan_triangles(*faces)
        if len(triangles) and (triangles.min() < 0 or triangles.max() >= n):
            raise ScanFormatError(path, f"a face refers to a vertex that does not exist "
                                  f"(the file has {n} vertices)",
                                  line=elements[[e.name for e in elements].index("face")].line)
    positions = np.column_stack([columns["x"], columns["y"], columns["z"]]).astype(np.float64)
    check_finite(path, positions, "vertex")
    color_names = _pick(COLOR_NAMES, props)
    colors = None
    metadata = {"format": f"PLY {fmt}", "obj_info": obj_info}
    if color_names:
        types = dict(vertex.properties)
        colors = _colors(path, [columns[c] for c in color_names], [types[c] for c in color_names],
                         header_lines, metadata)
    intensity = None
    for key in INTENSITY_NAMES:
        if key in props:
            intensity, metadata["intensity_encoding"] = _intensity_to_unit(columns[key])
            break
    normals = None
    if all(k in props for k in NORMAL_NAMES):
        normals = np.column_stack([columns[k] for k in NORMAL_NAMES]).astype(np.float32)
    used = set("xyz") | set(color_names or ()) | set(NORMAL_NAMES) | set(INTENSITY_NAMES)
    metadata["extra"] = {k: np.asarray(columns[k]) for k in props if k not in used}
    grid_shape = grid_index = None
    if grid_cells is not None:
        try:
            n_cols = int(obj_info.get("num_cols", 0))
            n_rows = int(obj_info.get("num_rows", 0))
        except ValueError:
            raise ScanFormatError(path, f"obj_info num_cols / num_rows must be integers, got "
                                  f"{obj_info.get('num_cols')!r} x {obj_info.get('num_rows')!r}") from None
        if n_cols * n_rows != len(grid_cells[0]):
            raise ScanFormatError(path, f"range_grid has {len(grid_cells[0])} cells but obj_info says "
                                  f"{n_cols} x {n_rows}")
        cell_of_vertex = np.full(n, -1, np.int64)
        lengths, values = grid_cells
        filled = np.flatnonzero(lengths > 0)
        if len(values) and (values.min() < 0 or values.max() >= n):
            raise ScanFormatError(path, "range_grid refers to a vertex that does not exist")
        cell_of_vertex[values] = filled
        if (cell_of_vertex >= 0).all():
            grid_shape, grid_index = (n_rows, n_cols), cell_of_vertex
    pose = np.eye(4) if pose is None else np.asarray(pose, np.float64)
    origin = pose[:3, 3].copy()
    if grid_cells is not None and n:
        origin = pose[:3, :3] @ _range_scan_viewpoint(positions) + pose[:3, 3]
    if not np.allclose(pose, np.eye(4)):
        positions = positions @ pose[:3, :3].T + pose[:3, 3]
        if normals is not None:
            normals = (normals @ pose[:3, :3].T.astype(np.float32)).astype(np.float32)
    scan = Scan(name or Path(path).stem, pose, origin, 0, n, grid_shape, grid_index)
    if comments.get("crs_wkt") or comments.get("crs_epsg"):
        cs = georef.CoordinateSystem()
        if comments.get("crs_wkt"):
            try:
                cs = georef.from_wkt(comments["crs_wkt"])
            except ValueError:
                cs = georef.CoordinateSystem(wkt=comments["crs_wkt"])
        if comments.get("crs_epsg", "").isdigit():
            cs.epsg = int(comments["crs_epsg"])
        metadata.update(cs.as_metadata())
        metadata["converted_to_metres"] = bool(convert_units) and georef.convert_to_metres(positions, cs)
        metadata["unit_scale"] = georef.unit_scale(cs) if metadata["converted_to_metres"] \
            else (1.0, 1.0, 1.0)
    scan_set = ScanSet(positions, colors, intensity, normals, [scan], path, metadata, triangles)
    scan_set.validate()
    return scan_set


def _fan_triangles(lengths, values):
    """(m, 3) int32 triangles of polygons given as ``lengths`` (k,) and their corners ``values``
    (sum(lengths),), each polygon fanned from its first corner; polygons of < 3 corners dropped."""
    lengths = np.asarray(lengths, np.int64)
    starts = np.cumsum(lengths) - lengths
    n_tris = np.maximum(lengths - 2, 0)
    first = np.repeat(starts, n_tris)
    k = np.arange(len(first)) - np.repeat(np.cumsum(n_tris) - n_tris, n_tris) + 1
    return np.column_stack([values[first], values[first + k], values[first + k + 1]]).astype(np.int32)


def _colors(path, channels, codes, header_lines, metadata):
    """Vertex colours as (n, 3) uint8, scaled by the types the header declares.

    The declared type decides, not the values (ASCII bodies arrive as float64, and a uchar
    colour of 0 or 1 was scaled as if it were a 0..1 float): integers of one byte are 0..255,
    wider integers 0..255 or, when any exceeds 255, 0..65535; floats 0..1 or, when any
    exceeds 1, 0..255. An integer the declared type cannot hold (ASCII only) is an error with
    its line; float colours outside their range are clamped and ``metadata["warnings"]`` says
    how many.
    """
    rgb = np.column_stack(channels).astype(np.float64)
    if rgb.size == 0:
        return rgb.astype(np.uint8)
    kinds = {np.dtype(c).kind for c in codes}
    if kinds <= {"i", "u"}:
        info = [np.iinfo(np.dtype(c)) for c in codes]
        low = np.array([i.min for i in info], np.float64)
        high = np.array([i.max for i in info], np.float64)
        bad = ((rgb < low) | (rgb > high) | (rgb != np.round(rgb))).any(axis=1)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ScanFormatError(path, f"vertex {row}: colour {rgb[row].tolist()} does not fit the "
                                  f"declared types {', '.join(codes)}", line=header_lines + row + 1)
        wide = max(np.dtype(c).itemsize for c in codes) > 1
        if wide and rgb.max() > 255:
            rgb = rgb / 257.0
        elif rgb.min() < 0:
            metadata.setdefault("warnings", []).append(
                f"{Path(path).name}: {int((rgb < 0).any(axis=1).sum())} vertices have negative "
                f"colours, clamped to 0")
    else:
        top = 1.0 if rgb.max() <= 1.0 else 255.0
        outside = ((rgb < 0) | (rgb > top)).any(axis=1)
        if outside.any():
            metadata.setdefault("warnings", []).append(
                f"{Path(path).name}: {int(outside.sum())} vertices have colours outside 0..{top:g}, "
                f"clamped")
        rgb = rgb * (255.0 / top)
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


def _read_binary_body(path, elements, body, fmt):
    endian = "<" if fmt == "binary_little_endian" else ">"
    data_size = Path(path).stat().st_size - body
    columns = None
    grid = None
    faces = None
    pos = 0
    buf = None
    with open(path, "rb") as f:
        for element in elements:
            if not element.has_lists:
                dtype = _scalar_dtype(element, endian)
                need = dtype.itemsize * element.count
                if pos + need > data_size:
                    raise ScanFormatError(path, f"truncated: element '{element.name}' declares "
                                          f"{element.count} items ({need} bytes) but only "
                                          f"{max(data_size - pos, 0)} bytes remain", line=element.line)
                if element.name == "vertex":
                    f.seek(body + pos)
                    columns = np.fromfile(f, dtype=dtype, count=element.count)
                pos += need
                continue
            if buf is None:
                f.seek(body)
                buf = np.frombuffer(f.read(), np.uint8)
            kinds, sizes, count_sizes = _walk_layout(element)
            # Every item takes at least its scalars and list counts: a count the remaining
            # bytes cannot hold is refused before the walk allocates per-item arrays (a
            # 226-byte file declaring 200,000,000 faces allocated 3.3 GB).
            least = int(np.where(kinds == 0, sizes, count_sizes).sum())
            if least * element.count > data_size - pos:
                raise ScanFormatError(path, f"truncated: element '{element.name}' declares "
                                      f"{element.count} items (at least {least * element.count} "
                                      f"bytes) but only {max(data_size - pos, 0)} bytes remain",
                                      line=element.line)
            target = -1
            if element.name == "range_grid":
                target = _grid_list(path, element, kinds)
            face_list = _face_list(element)
            if face_list is not None:
                target = face_list
            # per-item offsets are only needed for the range grid's and the faces' lists
            walk_items = element.count if target >= 0 else 0
            end, offsets, lengths = _walk_binary(buf, pos, element.count, kinds, sizes, count_sizes,
                                                 target, endian == ">", walk_items)
            if end < 0:
                raise ScanFormatError(path, f"truncated: element '{element.name}' ({element.count} "
                                      f"items) runs past the end of the file", line=element.line)
            if face_list is not None:
                item = element.properties[target][1][2]
                faces = (lengths, _gather_lists(buf, offsets, lengths, np.dtype(endian + item)))
            elif target >= 0:
                item = element.properties[target][1][2]
                try:
                    values = _gather(buf, offsets, lengths, np.dtype(endian + item))
                except ValueError as exc:
                    raise ScanFormatError(path, str(exc), line=element.line) from None
                grid = (lengths, values)
            pos = end
            if element.name == "vertex":
                break
    return columns, grid, faces


def _face_list(element):
    """Index of the face element's corner list property, or None for other elements."""
    if element.name != "face":
        return None
    for j, (name, kind) in enumerate(element.properties):
        if name in FACE_LIST_NAMES and isinstance(kind, tuple):
            return j
    return None


def _gather_lists(buf, offsets, lengths, dtype):
    """All items of variable-length binary lists, (sum(lengths),) int64 in list order."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    within = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    item_starts = np.repeat(offsets, lengths) + within * dtype.itemsize
    idx = item_starts[:, None] + np.arange(dtype.itemsize)
    return buf[idx].copy().view(dtype).ravel().astype(np.int64)


def _grid_list(path, element, kinds) -> int:
    """Index of the range grid's list property (IndexError before: a grid without a list)."""
    lists = np.flatnonzero(kinds)
    if not len(lists):
        raise ScanFormatError(path, "range_grid has no list property", line=element.line)
    return int(lists[0])


def _gather(buf, offsets, lengths, dtype):
    """Values of lists with 0 or 1 items (range grid) as (k,) int64 in cell order."""
    if len(lengths) and lengths.max() > 1:
        raise ValueError("range_grid cells must hold at most one vertex")
    starts = offsets[lengths > 0]
    idx = starts[:, None] + np.arange(dtype.itemsize)
    return buf[idx].copy().view(dtype).ravel().astype(np.int64)


def _read_ascii_body(path, elements, body, header_lines):
    columns = None
    grid = None
    faces = None
    line = header_lines
    offset = body
    with open(path, "rb") as f:
        for element in elements:
            if element.name == "vertex":
                text = NumericText(path, "PLY", start=offset, first_line=line)
                with text:
                    n_props = len(element.properties)
                    # each value takes at least a digit and a separator: a count the file
                    # cannot hold is refused before anything is allocated
                    if 2 * n_props * element.count - 1 > text.size - offset:
                        raise ScanFormatError(path, f"truncated: element 'vertex' declares "
                                              f"{element.count} vertices of {n_props} values, more "
                                              f"than the {max(text.size - offset, 0)} bytes after the "
                                              f"header can hold", line=element.line)
                    # blocks of at most 32 MB, however many properties the header lists
                    values, _ = text.read_rows(element.count, n_props, what="vertex",
                                               block_rows=max(1, (1 << 22) // max(n_props, 1)))
                    if len(values) < element.count:
                        raise ScanFormatError(path, f"truncated: element 'vertex' declares {element.count} "
                                              f"vertices, the file has {len(values)}", line=text.line)
                    offset = text.file.tell() - (text.end - text.pos)
                    line = text.line
                columns = {name: values[:, k] for k, (name, _) in enumerate(element.properties)}
                continue
            # Other elements: take the next `count` lines as tokens.
            f.seek(offset)
            lines = []
            for _ in range(element.count):
                raw = f.readline()
                if not raw:
                    raise ScanFormatError(path, f"truncated: element '{element.name}' declares "
                                          f"{element.count} items", line=line + len(lines) + 1)
                lines.append(raw)
            offset = f.tell()
            first_line = line + 1
            line += len(lines)
            face_list = _face_list(element)
            if face_list is not None:
                try:
                    tokens = np.array(b" ".join(lines).split(), dtype=np.float64)
                except ValueError:
                    raise ScanFormatError(path, "non-numeric token in a face", line=first_line) from None
                kinds, _, _ = _walk_layout(element)
                end, offsets, lengths = _walk_tokens(tokens, 0, element.count, kinds, face_list)
                if end < 0:
                    raise ScanFormatError(path, "face list lengths do not match their tokens",
                                          line=first_line)
                total = int(lengths.sum())
                within = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
                values = tokens[np.repeat(offsets, lengths) + within]
                if not np.array_equal(values, np.round(values)):
                    raise ScanFormatError(path, "a face corner is not a whole number", line=first_line)
                faces = (lengths, values.astype(np.int64))
                continue
            if element.name != "range_grid":
                continue
            try:
                tokens = np.array(b" ".join(lines).split(), dtype=np.float64)
            except ValueError:
                raise ScanFormatError(path, "non-numeric token in range_grid", line=first_line) from None
            kinds, _, _ = _walk_layout(element)
            target = _grid_list(path, element, kinds)
            end, offsets, lengths = _walk_tokens(tokens, 0, element.count, kinds, target)
            if end < 0:
                raise ScanFormatError(path, "range_grid list lengths do not match its tokens",
                                      line=first_line)
            if len(lengths) and lengths.max() > 1:
                raise ScanFormatError(path, "range_grid cells must hold at most one vertex",
                                      line=first_line)
            grid = (lengths, tokens[offsets[lengths > 0]].astype(np.int64))
    return columns, grid, faces


#: how far above a range scan's points (in their diagonals) its viewpoint is put (see below)
RANGE_VIEW_DIAGONALS = 5.0


def _range_scan_viewpoint(local: np.ndarray) -> np.ndarray:
    """(3,) where the scanner of a Stanford range scan stood, in the scan's own frame.

    A range image (``range_grid``) is stored in its scanner's frame looking down -Z, so the
    surface was seen from +Z (every scan of the bunny: its outward normals point +Z in the
    scan's frame, 0.65-0.73 on average). The Cyberware scanner sweeps a near-orthographic
    view, so the viewpoint goes well above the points, ``RANGE_VIEW_DIAGONALS`` of their
    diagonal: beams then run within a few degrees of -Z. The local origin, which was used
    before, lies inside the object: every triangle faced inwards.
    """
    low, high = local.min(axis=0), local.max(axis=0)
    diagonal = float(np.linalg.norm(high - low)) or 1.0
    return np.array([0.5 * (low[0] + high[0]), 0.5 * (low[1] + high[1]),
                     high[2] + RANGE_VIEW_DIAGONALS * diagonal])


def read_conf(path) -> ScanSet:
    """Read every ``bmesh`` range scan listed in a Stanford ``.conf``, registered.

    Returns
    -------
    ScanSet
        One :class:`Scan` per ``bmesh`` line, in file order, with ``pose`` = [R(q)^T | t].
    """
    path = str(path)
    folder = Path(path).parent
    parts = []
    with open(path, encoding="latin-1") as f:
        lines = f.readlines()
    for number, raw in enumerate(lines, 1):
        words = raw.split()
        if not words or words[0] in ("camera", "#") or words[0].startswith("#"):
            continue
        if words[0] != "bmesh":
            raise ScanFormatError(path, f"unknown .conf keyword {words[0]!r}", line=number)
        if len(words) != 9:
            raise ScanFormatError(path, f"bmesh line needs a file and 7 numbers, got {raw.strip()!r}",
                                  line=number)
        try:
            tx, ty, tz, qx, qy, qz, qw = (float(v) for v in words[2:])
        except ValueError:
            raise ScanFormatError(path, f"non-numeric value in {raw.strip()!r}", line=number) from None
        if not np.isfinite([tx, ty, tz, qx, qy, qz, qw]).all() or np.hypot.reduce([qx, qy, qz, qw]) == 0:
            raise ScanFormatError(path, "pose must be finite with a non-zero quaternion", line=number)
        pose = np.eye(4)
        pose[:3, :3] = quaternion_to_matrix(xyzw_to_wxyz([qx, qy, qz, qw])).T
        pose[:3, 3] = [tx, ty, tz]
        scan_path = folder / words[1]
        if not scan_path.is_file():
            raise ScanFormatError(path, f"scan file {words[1]!r} not found next to the .conf", line=number)
        parts.append(read_ply(scan_path, pose=pose, name=Path(words[1]).stem))
    if not parts:
        raise ScanFormatError(path, "empty .conf: no bmesh lines")
    scan_set = concatenate(parts, source=path)
    scan_set.metadata = {"format": "Stanford conf", "files": [p.source for p in parts]}
    scan_set.validate()
    return scan_set


def write_ply(path, scan_set: ScanSet, offset=None) -> None:
    """Write a scan set as binary little-endian PLY vertices.

    Properties: ``double x y z`` (float64, so survey coordinates survive), ``uchar red green
    blue``, ``float intensity`` and ``float nx ny nz`` when present; ``metadata["crs_wkt"]`` and
    ``["crs_epsg"]`` as ``comment crs_wkt`` / ``comment crs_epsg`` header lines. Written under a
    temporary name and renamed when complete.

    Parameters
    ----------
    path : str or Path
    scan_set : ScanSet
        Not modified.
    offset : (3,) float, optional
        Added to the positions in float64 before writing (a Blender object's recentring offset).
    """
    path = str(path)
    n = scan_set.n_points
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if scan_set.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    if scan_set.intensity is not None:
        fields += [("intensity", "<f4")]
    if scan_set.normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    table = np.empty(n, dtype=np.dtype(fields))
    positions = np.asarray(scan_set.positions, np.float64)
    if offset is not None:
        positions = positions + np.asarray(offset, np.float64)
    for k, axis in enumerate("xyz"):
        table[axis] = positions[:, k]
    if scan_set.colors is not None:
        for k, c in enumerate(("red", "green", "blue")):
            table[c] = scan_set.colors[:, k]
    if scan_set.intensity is not None:
        table["intensity"] = scan_set.intensity
    if scan_set.normals is not None:
        for k, c in enumerate(NORMAL_NAMES):
            table[c] = scan_set.normals[:, k]
    names = {"<f8": "double", "u1": "uchar", "<f4": "float"}
    header = ["ply", "format binary_little_endian 1.0", "comment written by ScanReel"]
    # The coordinate system travels as comments (PLY has no field for it); read_ply reads them.
    wkt = scan_set.metadata.get("crs_wkt")
    if wkt:
        header.append("comment crs_wkt " + " ".join(str(wkt).split()))
    if scan_set.metadata.get("crs_epsg"):
        header.append(f"comment crs_epsg {int(scan_set.metadata['crs_epsg'])}")
    header.append(f"element vertex {n}")
    header += [f"property {names[t]} {name}" for name, t in fields]
    header.append("end_header")
    with atomic_open(path, "wb") as out:
        out.write(("\n".join(header) + "\n").encode("utf-8"))
        table.tofile(out)


def write_ply_mesh(path, positions, triangles, *, vertex_colors=None, face_material=None,
                   comment: str = "written by ScanReel") -> None:
    """Write a triangle mesh as binary little-endian PLY (Blender's and MeshLab's readers load it).

    Parameters
    ----------
    path : str or Path
    positions : (n, 3) float
        Written as ``float x y z`` (float32: meant for local coordinates, not survey ones).
    triangles : (m, 3) int
        ``property list uchar int vertex_indices``.
    vertex_colors : (n, 3) uint8, optional
        ``uchar red green blue``.
    face_material : (m,) uint8, optional
        A ``uchar material`` face property (e.g. the row of a material table).
    comment : str
        One header comment line.

    Written under a temporary name and renamed when complete (:mod:`addon.formats.atomic`).
    """
    positions = np.asarray(positions)
    triangles = np.asarray(triangles)
    vertex_fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if vertex_colors is not None:
        vertex_fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(positions), dtype=vertex_fields)
    for k, name in enumerate("xyz"):
        vertices[name] = positions[:, k]
    if vertex_colors is not None:
        for k, name in enumerate(("red", "green", "blue")):
            vertices[name] = vertex_colors[:, k]
    face_fields = [("n", "u1"), ("v", "<i4", (3,))]
    if face_material is not None:
        face_fields.append(("material", "u1"))
    faces = np.empty(len(triangles), dtype=face_fields)
    faces["n"] = 3
    faces["v"] = triangles
    if face_material is not None:
        faces["material"] = face_material
    header = ["ply", "format binary_little_endian 1.0", f"comment {comment}",
              f"element vertex {len(vertices)}"]
    header += [f"property float {c}" for c in "xyz"]
    if vertex_colors is not None:
        header += [f"property uchar {c}" for c in ("red", "green", "blue")]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    if face_material is not None:
        header.append("property uchar material")
    header.append("end_header")
    with atomic_open(path, "wb") as out:
        out.write(("\n".join(header) + "\n").encode("ascii"))
        out.write(vertices.tobytes())
        out.write(faces.tobytes())
