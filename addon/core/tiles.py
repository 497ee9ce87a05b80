"""Out-of-core meshing and simplification in spatial tiles, for scans that do not fit in memory.

The scan is split on an x/y grid of square cells (:class:`TileGrid`). Each tile holds the points
of its cell plus an overlap margin on every side, spilled to flat binary files in a folder
(:class:`TileWriter`, :class:`TileStore`), so the whole scan is never in memory at once.
:func:`process_tile` then works on one tile only:

1. mesh the tile's points with the normal chain (:func:`addon.core.scanmesh.mesh_scan_set`:
   per-station grids, fusion of overlapping stations, dropout holes closed);
2. keep the triangles whose centroid (of the *input* positions, which every tile sees
   bit-identically) lies in the tile's own cell: every triangle belongs to exactly one cell, and
   the margin makes the neighbourhood of a cell-border triangle the same in both tiles, so the
   two tiles agree on the triangles along their common border;
3. lock the vertices the cut runs through (used by kept and by cut-off triangles) and simplify
   the rest of the tile (:func:`addon.core.simplify.simplify` with ``locked=``).

:func:`stitch` merges the tiles' meshes: vertices are keyed by the global index of the scan point
they continue (``birth``), so the locked border vertices of two neighbouring tiles are the same
vertex; faces repeated by two tiles are dropped (counted in the report). The seam band, the
faces within one ring of a border vertex, is then simplified with every other vertex locked, so
the seams reach the same density as the tiles. The output has the form of
:func:`addon.core.reconstruct.reconstruct`'s: positions, triangles, ``birth_vertex`` (indices into
the input points), colours and intensity.

:func:`run_tiled` is the whole job on one machine; :mod:`addon.core.tiles_dask` runs the same
:func:`process_tile` calls as Dask tasks. ``python -m addon.formats.tiled INPUT OUTPUT.ply`` (:mod:`addon.formats.tiled`) is the
command line (see ``--help``).

Peak memory is about one tile's meshing and simplification plus the simplified output: choose
``tile_size`` so that a tile holds a few million points.

Tile files (``folder/tile_IX_IY/``): ``positions.f64`` (k, 3), ``gid.i64`` (k,) global point
index, ``station.i32`` (k,), ``grid.i64`` (k,) grid cell (-1 when unstructured), ``colors.u8``
(k, 3) and ``intensity.f32`` (k,) when the scan has them; ``folder/manifest.json`` holds the grid,
the stations (name, pose, origin, grid shape) and the point counts.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .scanset import Scan, ScanSet

#: Default overlap margin in metres: wider than the fusion's denoising window, its dropout
#: holes (24 border edges) and its overlap test at the demo's point spacing, so that a tile
#: meshes the triangles along its cell border exactly as its neighbour does.
DEFAULT_MARGIN = 1.0
MANIFEST = "manifest.json"
#: Width of the seam band in rings of faces around the border vertices: the tiles leave the
#: border strip dense, and the seam pass needs room on both sides to bring it to the target.
SEAM_RINGS = 3
#: With ``final="global"`` (the default) each tile simplifies only to this multiple of the target
#: ratio, and :func:`stitch` makes the last collapses over the stitched mesh at once: the collapses
#: that decide where detail stays then compete for one budget by error, as in memory. With every
#: tile at the ratio itself (``final="seam"``) flat tiles keep as many faces as detailed ones.
#: 300 k demo, 8 m tiles, 10 %, RMS against the theatre: in memory 8.24 mm, global 9.09 mm
#: (53.7 s), seam 11.19 mm (84.5 s; the tiles simplify further). The price is memory: that pass
#: holds this multiple of the output in the simplifier.
GLOBAL_FACTOR = 2.0


@dataclass(frozen=True)
class TileGrid:
    """An x/y grid of square cells; the outer cells reach to infinity so every point has a cell.

    x0, y0 : lower corner of cell (0, 0); size : cell edge; nx, ny : cells along x and y.
    """

    x0: float
    y0: float
    size: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, lo, hi, size: float) -> "TileGrid":
        """The grid of ``size`` cells over the x/y box ``lo`` .. ``hi`` (each (2,) or longer)."""
        if not (size > 0 and math.isfinite(size)):
            raise ValueError(f"tile size must be a positive number of metres, got {size}")
        lo = np.asarray(lo, np.float64)[:2]
        hi = np.asarray(hi, np.float64)[:2]
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError(f"tile grid bounds must be finite, got {lo} .. {hi}")
        n = np.maximum(1, np.ceil((hi - lo) / size - 1e-9)).astype(int)
        if int(n[0]) * int(n[1]) > 100_000:
            raise ValueError(f"tile size {size} gives {n[0]} x {n[1]} tiles; use a larger tile size")
        return cls(float(lo[0]), float(lo[1]), float(size), int(n[0]), int(n[1]))

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (ix, iy), each (k,) int64, of the points ``xy`` (k, 2+)."""
        ix = np.floor((xy[:, 0] - self.x0) / self.size)
        iy = np.floor((xy[:, 1] - self.y0) / self.size)
        return (np.clip(ix, 0, self.nx - 1).astype(np.int64),
                np.clip(iy, 0, self.ny - 1).astype(np.int64))

    def keys(self) -> list[tuple[int, int]]:
        return [(ix, iy) for iy in range(self.ny) for ix in range(self.nx)]

    def to_json(self) -> dict:
        return {"x0": self.x0, "y0": self.y0, "size": self.size, "nx": self.nx, "ny": self.ny}


def tile_name(key) -> str:
    return f"tile_{int(key[0]):03d}_{int(key[1]):03d}"


_FIELDS = {"positions": ("f64", np.float64, 3), "gid": ("i64", np.int64, 1),
           "station": ("i32", np.int32, 1), "grid": ("i64", np.int64, 1),
           "colors": ("u8", np.uint8, 3), "intensity": ("f32", np.float32, 1)}


class TileWriter:
    """Streams points into per-tile files: call :meth:`add` with any number of chunks, then :meth:`close`.

    Parameters
    ----------
    folder : str or Path
        Created; must be empty or absent (the tiles of an earlier split are never mixed in).
    grid : TileGrid
    margin : float
        Each tile also gets the points within this distance (x or y) outside its cell. At most
        half the tile size, so a point goes to at most four tiles.
    """

    def __init__(self, folder, grid: TileGrid | None, margin: float = DEFAULT_MARGIN, source: str = "",
                 tile_size: float | None = None):
        if grid is None:
            # An open grid, for a scan whose extent is known only once it has all been read (a
            # file streamed in chunks): cells of ``tile_size`` on multiples of it, unbounded;
            # :meth:`close` fixes the grid to the cells that hold points.
            grid = TileGrid.covering((0.0, 0.0), (tile_size, tile_size), tile_size if tile_size else -1.0)
            self.open = True
        else:
            self.open = False
        if not (0 <= margin <= grid.size / 2):
            raise ValueError(f"tile margin must be in [0, tile size / 2] = [0, {grid.size / 2:g}], got {margin}")
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise ValueError(f"{self.folder}: tile folder is not empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.grid, self.margin, self.source = grid, float(margin), source
        self.stations: list[dict] = []
        self.counts: dict[tuple[int, int], int] = {}
        self.n_points = 0
        self.has = None                  # (colors, intensity) fixed by the first chunk
        self.own_lo = self.own_hi = None  # open grid: the cells points lie in (not their margins)

    def _cells(self, xy):
        """Cell indices (ix, iy) of ``xy`` (k, 2+): clipped to the grid, or unbounded when open."""
        if not self.open:
            return self.grid.cell_of(xy)
        return (np.floor(xy[:, 0] / self.grid.size).astype(np.int64),
                np.floor(xy[:, 1] / self.grid.size).astype(np.int64))

    def _station_id(self, scan: Scan) -> int:
        for k, s in enumerate(self.stations):
            if s["name"] == scan.name:
                return k
        self.stations.append({"name": scan.name, "pose": np.asarray(scan.pose, float).tolist(),
                              "origin": np.asarray(scan.origin, float).tolist(),
                              "grid_shape": None if scan.grid_shape is None else list(scan.grid_shape)})
        return len(self.stations) - 1

    def add(self, chunk: ScanSet) -> None:
        """Append the points of ``chunk`` (a ScanSet; a station may continue over several chunks).

        Its points get the global indices ``n_points .. n_points + len``, in order.
        """
        n = chunk.n_points
        if n == 0:
            return
        from .scanmesh import check_scan_positions

        positions = check_scan_positions(chunk)
        has = (chunk.colors is not None, chunk.intensity is not None)
        if self.has is None:
            self.has = has
        elif has != self.has:
            raise ValueError(f"{chunk.source or 'chunk'}: every chunk must have the same attributes "
                             f"(colours, intensity) as the first")
        scans = chunk.scans or [Scan("points", np.eye(4), np.zeros(3), 0, n)]
        station = np.empty(n, np.int32)
        cells = np.full(n, -1, np.int64)
        for scan in scans:
            station[scan.slice] = self._station_id(scan)
            if scan.grid_index is not None:
                cells[scan.slice] = scan.grid_index
        gid = np.arange(self.n_points, self.n_points + n, dtype=np.int64)
        columns = {"positions": positions, "gid": gid, "station": station, "grid": cells}
        if has[0]:
            columns["colors"] = np.asarray(chunk.colors, np.uint8)
        if has[1]:
            columns["intensity"] = np.asarray(chunk.intensity, np.float32)
        g, m = self.grid, self.margin
        if self.open:
            own_x, own_y = self._cells(positions)
            lo = np.array([own_x.min(), own_y.min()])
            hi = np.array([own_x.max(), own_y.max()])
            self.own_lo = lo if self.own_lo is None else np.minimum(self.own_lo, lo)
            self.own_hi = hi if self.own_hi is None else np.maximum(self.own_hi, hi)
        lo_x, lo_y = self._cells(positions - m)
        hi_x, hi_y = self._cells(positions + m)
        # a point goes to each distinct (x, y) pair of its low/high cells: at most four tiles
        for use_hi_x in (False, True):
            for use_hi_y in (False, True):
                sel = np.ones(n, bool)
                if use_hi_x:
                    sel &= hi_x != lo_x
                if use_hi_y:
                    sel &= hi_y != lo_y
                rows = np.flatnonzero(sel)
                if len(rows) == 0:          # no point of this chunk crosses that way
                    continue
                ix = np.where(use_hi_x, hi_x, lo_x)[sel]
                iy = np.where(use_hi_y, hi_y, lo_y)[sel]
                # one sort key per cell; an open grid's cells may be negative or far apart
                order = np.lexsort((iy, ix))
                ix, iy, rows = ix[order], iy[order], rows[order]
                starts = np.flatnonzero(np.r_[True, (ix[1:] != ix[:-1]) | (iy[1:] != iy[:-1])])
                ends = np.r_[starts[1:], len(ix)]
                for a, b in zip(starts, ends):
                    key = (int(ix[a]), int(iy[a]))
                    pick = rows[a:b]
                    folder = self.folder / tile_name(key)
                    folder.mkdir(exist_ok=True)
                    for name, values in columns.items():
                        with open(folder / f"{name}.{_FIELDS[name][0]}", "ab") as out:
                            out.write(np.ascontiguousarray(values[pick]).tobytes())
                    self.counts[key] = self.counts.get(key, 0) + len(pick)
        self.n_points += n

    def close(self, fuse: bool | None = None, intensity_transform=None) -> "TileStore":
        """Write the manifest and return the store. ``fuse``: None fuses when there are several stations.

        ``intensity_transform`` (shift, scale): the tiles hold raw intensities (a streamed file's,
        whose encoding depends on its whole range) and :meth:`TileStore.load` gives
        ``clip((raw + shift) * scale, 0, 1)``.
        """
        if self.n_points == 0:
            raise ValueError(f"{self.source or 'scan'}: no points to tile")
        if self.open:
            self._fix_open_grid()
        manifest = {"version": 1, "grid": self.grid.to_json(), "margin": self.margin,
                    "source": self.source, "n_points": self.n_points, "stations": self.stations,
                    "colors": bool(self.has[0]), "intensity": bool(self.has[1]),
                    "fuse": bool(len(self.stations) > 1 if fuse is None else fuse),
                    "tiles": [[k[0], k[1], c] for k, c in sorted(self.counts.items())]}
        if intensity_transform is not None:
            manifest["intensity_transform"] = [float(v) for v in intensity_transform]
        if self.source and os.path.isfile(self.source):
            # a resumed job reuses this split only while the file is the same one
            manifest["source_stat"] = source_stat(self.source)
        tmp = self.folder / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, self.folder / MANIFEST)
        return TileStore(self.folder)


    def _fix_open_grid(self):
        """Fix an open grid to the cells the points lie in: renumber their folders from (0, 0)
        and drop the tiles that only hold margins beyond the outer cells (the outer cells of a
        fixed grid reach to infinity, so those points are in the outer cells already)."""
        lo, hi = self.own_lo, self.own_hi
        n = hi - lo + 1
        if int(n[0]) * int(n[1]) > 100_000:
            raise ValueError(f"tile size {self.grid.size} gives {n[0]} x {n[1]} tiles; use a larger tile size")
        size = self.grid.size
        self.grid = TileGrid(float(lo[0] * size), float(lo[1] * size), size, int(n[0]), int(n[1]))
        moves, counts = [], {}
        for key, count in self.counts.items():
            folder = self.folder / tile_name(key)
            new = (key[0] - int(lo[0]), key[1] - int(lo[1]))
            if not (0 <= new[0] < n[0] and 0 <= new[1] < n[1]):
                shutil.rmtree(folder)
                continue
            # through a temporary name: a tile's new name may still be another tile's old one
            tmp = self.folder / ("move_" + tile_name(key))
            folder.rename(tmp)
            moves.append((tmp, new))
            counts[new] = count
        for tmp, new in moves:
            tmp.rename(self.folder / tile_name(new))
        self.counts = counts
        self.open = False


def source_stat(path) -> list:
    """[size in bytes, modification time in ns] of a scan file: what tells a resumed job that
    the file it split is still the same file."""
    st = os.stat(path)
    return [int(st.st_size), int(st.st_mtime_ns)]


class TileStore:
    """A folder of tiles written by :class:`TileWriter` (read-only; any process may open it)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        path = self.folder / MANIFEST
        if not path.is_file():
            raise ValueError(f"{self.folder}: not a tile folder (no {MANIFEST})")
        m = json.loads(path.read_text())
        self.manifest = m
        self.grid = TileGrid(**m["grid"])
        self.margin = float(m["margin"])
        self.n_points = int(m["n_points"])
        self.counts = {(int(a), int(b)): int(c) for a, b, c in m["tiles"]}

    def keys(self) -> list[tuple[int, int]]:
        """The tiles that hold points, in a fixed order."""
        return sorted(self.counts, key=lambda k: (k[1], k[0]))

    def load(self, key, name: str) -> np.ndarray | None:
        """One column of a tile (memory-mapped), or None when the scan lacks it."""
        suffix, dtype, width = _FIELDS[name]
        path = self.folder / tile_name(key) / f"{name}.{suffix}"
        if not path.is_file():
            return None
        values = np.fromfile(path, dtype=dtype) if path.stat().st_size else np.zeros(0, dtype)
        transform = self.manifest.get("intensity_transform")
        if name == "intensity" and transform is not None:
            shift, scale = transform
            if shift:
                values += np.float32(shift)
            values *= np.float32(scale)
            np.clip(values, 0.0, 1.0, out=values)
        return values.reshape(-1, 3) if width == 3 else values

    def scan_set(self, key) -> tuple[ScanSet, np.ndarray]:
        """The tile's points as a ScanSet (stations contiguous) and their global indices (k,) int64."""
        positions = self.load(key, "positions")
        gid = self.load(key, "gid")
        station = self.load(key, "station")
        cells = self.load(key, "grid")
        order = np.lexsort((gid, station))
        scans = []
        bounds = np.searchsorted(station[order], np.arange(len(self.manifest["stations"]) + 1))
        for k, info in enumerate(self.manifest["stations"]):
            a, b = int(bounds[k]), int(bounds[k + 1])
            if b == a:
                continue
            shape = None if info["grid_shape"] is None else tuple(info["grid_shape"])
            index = None
            if shape is not None:
                shape, index = crop_grid(shape, cells[order[a:b]])
            scans.append(Scan(info["name"], np.array(info["pose"]), np.array(info["origin"]), a, b,
                              shape, index))
        colors = self.load(key, "colors")
        intensity = self.load(key, "intensity")
        scan_set = ScanSet(positions[order], None if colors is None else colors[order],
                           None if intensity is None else intensity[order], None, scans,
                           f"{self.manifest['source'] or 'scan'} {tile_name(key)}")
        return scan_set, gid[order]


#: columns a cropped tile keeps clear of a range image's first and last: more than the widest
#: range-image window (the 5x5 fits, the crease look-up 5 pixels away)
CROP_HALO = 16


def crop_grid(grid_shape, grid_index: np.ndarray) -> tuple[tuple[int, int], np.ndarray]:
    """The smallest window of a station's range image that holds a tile's cells.

    A tile sees a small part of each station, but its cells index the station's whole range
    image; every range-image step (denoising, plane fits, the grid triangulation) costs the
    image's pixels, so on a 100 M-point scan each tile paid for two 50 M-pixel images. Rows are
    always cropped (they do not wrap); columns only when the tile's cells stay ``CROP_HALO``
    columns clear of the first and the last, so no window of a full turn's wrap-around reaches
    across the cut (a tile near the seam keeps the whole width). Empty pixels outside the window
    never contribute to a window's result.

    Parameters
    ----------
    grid_shape : (rows, columns)
    grid_index : (k,) int64 flat cells ``row * columns + column``

    Returns
    -------
    ((rows', columns'), (k,) int64 cells in the window)
    """
    rows, cols = (int(v) for v in grid_shape)
    cells = np.asarray(grid_index, np.int64)
    if len(cells) == 0 or cells.min() < 0 or cells.max() >= rows * cols:
        return (rows, cols), cells          # the mesher reports a bad index with its message
    r, c = np.divmod(cells, cols)
    r0, r1 = int(r.min()), int(r.max()) + 1
    c0, c1 = int(c.min()), int(c.max()) + 1
    if c0 < CROP_HALO or c1 > cols - CROP_HALO:
        c0, c1 = 0, cols
    return (r1 - r0, c1 - c0), (r - r0) * (c1 - c0) + (c - c0)


def split_scan_set(scan_set: ScanSet, folder, tile_size: float, margin: float = DEFAULT_MARGIN,
                   chunk: int = 4_000_000) -> TileStore:
    """Spill an in-memory scan set into tiles (``chunk`` points at a time); global index = row."""
    from .scanmesh import check_scan_positions

    positions = check_scan_positions(scan_set)
    grid = TileGrid.covering(positions.min(axis=0), positions.max(axis=0), tile_size)
    writer = TileWriter(folder, grid, margin, scan_set.source)
    scans = scan_set.scans or [Scan("points", np.eye(4), np.zeros(3), 0, len(positions))]
    for scan in scans:
        for a in range(scan.start, scan.stop, chunk):
            b = min(scan.stop, a + chunk)
            piece = Scan(scan.name, scan.pose, scan.origin, 0, b - a, scan.grid_shape,
                         None if scan.grid_index is None else scan.grid_index[a - scan.start:b - scan.start])
            pick = lambda v: None if v is None else v[a:b]  # noqa: E731
            writer.add(ScanSet(positions[a:b], pick(scan_set.colors), pick(scan_set.intensity),
                               None, [piece], scan_set.source))
    return writer.close(fuse=len(scans) > 1)


@dataclass
class TileResult:
    """One tile's simplified mesh (see :func:`process_tile`); arrays as in the result file."""

    key: tuple
    n_points: int
    n_meshed: int
    n_faces: int
    n_locked: int
    seconds: float
    path: str
    host: str = ""
    notes: list = field(default_factory=list)


def result_path(store_folder, key, out_folder=None) -> Path:
    return Path(out_folder or Path(store_folder) / "results") / f"{tile_name(key)}.npz"


def job_fingerprint(store_folder, target_ratio: float, mesh_options: dict | None, method: str,
                    final: str) -> str:
    """What makes a tile's result: the tile store (its manifest) and the job's settings, as text.

    A result file carries it, so a resumed job reuses only results that the same job on the
    same tiles made; any other file is made again.
    """
    manifest = (Path(store_folder) / MANIFEST).read_bytes()
    return json.dumps({"store": hashlib.sha256(manifest).hexdigest(), "ratio": float(target_ratio),
                       "method": method, "final": final,
                       "mesh_options": sorted((str(k), repr(v)) for k, v in (mesh_options or {}).items())},
                      sort_keys=True)


def load_result(store_folder, key, fingerprint: str, out_folder=None) -> "TileResult | None":
    """The tile's result file when it exists, is whole and was made by the job ``fingerprint``
    describes (:func:`job_fingerprint`); None otherwise (the tile must be made again)."""
    path = result_path(store_folder, key, out_folder)
    if not path.is_file():
        return None
    try:
        with np.load(path) as f:
            if "job" not in f.files or str(f["job"]) != fingerprint:
                return None
            n_faces, n_locked = len(f["triangles"]), int(f["border"].sum())
            return TileResult((int(key[0]), int(key[1])), int(f["n_points"]), int(f["n_meshed"]),
                              n_faces, n_locked, float(f["seconds"]), str(path), "", ["reused"])
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):   # a torn or foreign file
        return None


def process_tile(store_folder, key, target_ratio: float = 1.0, mesh_options: dict | None = None,
                 out_folder=None, method: str = "quadric", final: str = "global") -> TileResult:
    """Mesh, cut and simplify one tile; write its result file atomically and describe it.

    ``final`` is :func:`stitch`'s: with ``"global"`` the tile is simplified to
    ``GLOBAL_FACTOR * target_ratio`` only (the stitched mesh gets the rest), with ``"seam"`` to
    ``target_ratio``.

    The result (``out_folder/tile_IX_IY.npz``, default ``store_folder/results``) holds
    ``positions`` (n, 3) float64, ``triangles`` (m, 3) int32, ``gid`` (n,) int64 (global scan
    point each vertex continues), ``border`` (n,) bool (the locked cut vertices), ``colors``
    (n, 3) uint8 / ``intensity`` (n,) float32 when the scan has them, and ``n_meshed`` (faces
    of the cell before simplification). Deterministic: the same tile gives the same file on any
    machine, so a task that is lost and redone elsewhere gives the same result.
    """
    from .scanmesh import mesh_scan_set
    from .simplify import simplify

    t0 = time.perf_counter()
    given_ratio = target_ratio
    store = TileStore(store_folder)
    key = (int(key[0]), int(key[1]))
    scan_set, gid = store.scan_set(key)
    notes = []
    options = dict(mesh_options or {})
    options.setdefault("fuse", store.manifest["fuse"])
    # stitch() keys vertices by the scan point they continue: the fusion's crease points
    # (new vertices born of a scan point) would merge with that point, so tiles keep every
    # vertex a scan point
    options.setdefault("split_creases", False)
    empty = (np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int32))
    try:
        positions, triangles, birth = mesh_scan_set(scan_set, **options)[:3]
    except ValueError as exc:      # a tile of sky or a handful of points: nothing to mesh
        notes.append(str(exc))
        positions, triangles, birth = empty
    raw = scan_set.positions[birth]
    triangles = np.asarray(triangles, np.int64)
    if len(triangles):
        centroid = (raw[triangles[:, 0], :2] + raw[triangles[:, 1], :2] + raw[triangles[:, 2], :2]) / 3.0
        ix, iy = store.grid.cell_of(centroid)
        keep = (ix == key[0]) & (iy == key[1])
    else:
        keep = np.zeros(0, bool)
    used_kept = np.zeros(len(positions), bool)
    used_kept[triangles[keep].ravel()] = True
    used_cut = np.zeros(len(positions), bool)
    used_cut[triangles[~keep].ravel()] = True
    border = used_kept & used_cut
    # compact to the cell's own triangles
    used = np.flatnonzero(used_kept)
    renumber = np.full(len(positions), -1, np.int64)
    renumber[used] = np.arange(len(used))
    tri = renumber[triangles[keep]].astype(np.int32)
    pos, birth, border = positions[used], birth[used], border[used]
    attrs = {}
    if scan_set.colors is not None:
        attrs["colors"] = scan_set.colors[birth]
    if scan_set.intensity is not None:
        attrs["intensity"] = scan_set.intensity[birth]
    n_meshed = len(tri)
    if final not in ("global", "seam"):
        raise ValueError(f"final must be 'global' or 'seam', got {final!r}")
    if final == "global":
        target_ratio = min(1.0, GLOBAL_FACTOR * target_ratio)
    if target_ratio < 1.0 and n_meshed >= 8 and not border.all():
        # the faces at the cut keep their density until the seam pass: the interior alone gets
        # the ratio, or it would pay for the locked strip and end coarser than the in-memory mesh
        n_touch = int(border[tri].any(axis=1).sum())
        target = int(round(target_ratio * (n_meshed - n_touch))) + n_touch
        pos, tri, b2 = simplify(pos, tri, target_count=min(target, n_meshed), method=method,
                                attributes={k: v for k, v in attrs.items() if k == "colors"},
                                locked=border, what=f"{scan_set.source}")[:3]
        birth, border = birth[b2], border[b2]
        attrs = {k: v[b2] for k, v in attrs.items()}
    out = result_path(store_folder, key, out_folder)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.npz")
    seconds = time.perf_counter() - t0
    np.savez(tmp, positions=np.asarray(pos, np.float64), triangles=np.asarray(tri, np.int32),
             gid=gid[birth].astype(np.int64), border=border, n_meshed=np.int64(n_meshed),
             n_points=np.int64(scan_set.n_points), seconds=np.float64(seconds),
             job=np.str_(job_fingerprint(store_folder, given_ratio, mesh_options, method, final)), **attrs)
    os.replace(tmp, out)
    import socket

    return TileResult(key, scan_set.n_points, n_meshed, len(tri), int(border.sum()),
                      seconds, str(out), socket.gethostname(), notes)


@dataclass
class TiledMesh:
    """The stitched mesh; arrays as :class:`addon.core.reconstruct.Reconstruction`.

    birth_vertex : (n,) int64, global index of the input point each vertex continues.
    duplicates : faces that two tiles both made (dropped).
    conflicts : faces dropped where two tiles meshed a border edge differently
        (:func:`_resolve_conflicts`).
    """

    positions: np.ndarray
    triangles: np.ndarray
    birth_vertex: np.ndarray
    attributes: dict
    n_meshed: int
    n_seam_faces: int = 0
    duplicates: int = 0
    conflicts: int = 0
    tiles: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


def stitch(paths, target_ratio: float = 1.0, method: str = "quadric", seam: bool = True,
           final: str = "global") -> TiledMesh:
    """Merge the tiles' result files into one mesh and simplify it to ``target_ratio``.

    Vertices with the same global index are one vertex (the locked border vertices two tiles
    share); a face two tiles both made is kept once. With ``target_ratio`` < 1:

    * ``final="global"`` (tiles from :func:`process_tile` with the same ``final``): the whole
      stitched mesh is simplified to ``target_ratio`` of all the meshed faces, borders free
      (peak memory: the simplifier on ``GLOBAL_FACTOR`` times the output);
    * ``final="seam"`` (and ``seam``): only the faces within ``SEAM_RINGS`` rings of a border
      vertex are simplified, every other vertex locked, towards ``target_ratio`` of all the
      meshed faces (peak memory: the band).
    """
    from .simplify import simplify

    if final not in ("global", "seam"):
        raise ValueError(f"final must be 'global' or 'seam', got {final!r}")
    t0 = time.perf_counter()
    parts = [dict(np.load(p)) for p in paths]
    parts = [p for p in parts if len(p["triangles"])]
    tile_of_face = np.concatenate([np.full(len(p["triangles"]), k, np.int32) for k, p in enumerate(parts)]) \
        if parts else np.zeros(0, np.int32)
    n_meshed = int(sum(int(p["n_meshed"]) for p in parts))
    if not parts:
        raise ValueError("tiled mesh: no tile gave a triangle")
    gid_all = np.concatenate([p["gid"] for p in parts])
    border_all = np.concatenate([p["border"] for p in parts]).astype(bool)
    # Tiles share a vertex by the scan point it continues, but only a point some tile locked at
    # its cut: inside a tile the simplifier splits a vertex where fans touch into one copy per
    # fan, all continuing the same scan point, and merging those back would make the edges
    # their fans came to share non-manifold
    shared = np.isin(gid_all, gid_all[border_all])
    keys = np.where(shared, gid_all, -1 - np.arange(len(gid_all), dtype=np.int64))
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    gids = gid_all[first]
    offsets = np.cumsum([0] + [len(p["gid"]) for p in parts])
    triangles = np.concatenate([inverse[p["triangles"].astype(np.int64) + o]
                                for p, o in zip(parts, offsets[:-1])])
    positions = np.concatenate([p["positions"] for p in parts])[first]
    border = np.zeros(len(gids), bool)
    border[inverse[border_all]] = True
    attributes = {}
    for name in ("colors", "intensity"):
        if all(name in p for p in parts):
            attributes[name] = np.concatenate([p[name] for p in parts])[first]
    del parts, gid_all, inverse
    # a face both tiles made (its corners in the same order up to rotation) is kept once
    rot = np.argmin(triangles, axis=1)
    canon = np.stack([triangles[np.arange(len(triangles)), (rot + k) % 3] for k in range(3)], axis=1)
    order = np.lexsort((canon[:, 2], canon[:, 1], canon[:, 0]))
    sorted_canon = canon[order]
    repeat = np.zeros(len(order), bool)
    repeat[1:] = (sorted_canon[1:] == sorted_canon[:-1]).all(axis=1)
    del sorted_canon, canon
    unique_rows = np.sort(order[~repeat])        # the first of each repeated face stays
    duplicates = len(triangles) - len(unique_rows)
    triangles = triangles[unique_rows].astype(np.int32)
    triangles, conflicts = _resolve_conflicts(triangles, tile_of_face[unique_rows])
    seconds = {"merge": time.perf_counter() - t0}
    n_seam = 0
    if final == "global" and target_ratio < 1.0:
        t1 = time.perf_counter()
        target = int(round(target_ratio * n_meshed))
        if target < len(triangles) and len(triangles) >= 8:
            sub_attrs = {"colors": attributes["colors"]} if "colors" in attributes else None
            positions, triangles, b2 = simplify(positions, triangles, target_count=target, method=method,
                                                attributes=sub_attrs, what="tiled mesh")[:3]
            gids = gids[b2]
            attributes = {k: v[b2] for k, v in attributes.items()}
        seconds["global"] = time.perf_counter() - t1
    elif final == "seam" and seam and target_ratio < 1.0 and border.any():
        t1 = time.perf_counter()
        # the band: faces within SEAM_RINGS rings of a border vertex
        ring = border.copy()
        for _ in range(SEAM_RINGS):
            band = ring[triangles].any(axis=1)
            ring[triangles[band].ravel()] = True
        band = ring[triangles].any(axis=1)
        outside = np.zeros(len(positions), bool)
        outside[triangles[~band].ravel()] = True
        band_tri = triangles[band]
        used = np.unique(band_tri.ravel())
        renumber = np.full(len(positions), -1, np.int64)
        renumber[used] = np.arange(len(used))
        sub_tri = renumber[band_tri].astype(np.int32)
        # the simplifier sees only the band: a collapse into a vertex with faces outside it
        # could break the link condition there, so the band vertices next to those are locked too
        fixed = outside[used]
        near_fixed = np.zeros(len(used), bool)
        near_fixed[sub_tri[fixed[sub_tri].any(axis=1)].ravel()] = True
        n_seam = len(sub_tri)
        # the band's share of the target: what is left of the budget once the tiles are counted
        target = int(round(target_ratio * n_meshed)) - int((~band).sum())
        target = min(len(sub_tri), max(target, int(round(target_ratio * len(sub_tri)))))
        if target < len(sub_tri) and len(sub_tri) >= 8 and not near_fixed.all():
            sub_attrs = {"colors": attributes["colors"][used]} if "colors" in attributes else None
            p2, t2, b2 = simplify(positions[used], sub_tri, target_count=target, method=method,
                                  attributes=sub_attrs, locked=near_fixed, what="tile seams",
                                  # the band's rim loops are not holes: the faces outside fill them
                                  close_holes=0)[:3]
            keep_out = triangles[~band]
            # the seam's vertices continue old ones: outside vertices are locked, so they survive;
            # the first vertex continuing an old one takes its place, further copies (a vertex
            # split where fans touch) are appended
            old = used[b2]
            _, first_copy = np.unique(old, return_index=True)
            extra = np.ones(len(old), bool)
            extra[first_copy] = False
            n_old = len(positions)
            slot = old.copy()
            slot[extra] = n_old + np.arange(int(extra.sum()))
            alive = np.zeros(n_old + int(extra.sum()), bool)
            alive[keep_out.ravel()] = True
            alive[slot] = True
            new_index = np.full(len(alive), -1, np.int64)
            new_index[np.flatnonzero(alive)] = np.arange(int(alive.sum()))
            seam_positions = np.concatenate([positions, p2[extra]])
            seam_positions[slot] = p2
            triangles = np.concatenate([new_index[keep_out], new_index[slot][t2]]).astype(np.int32)
            positions = seam_positions[alive]
            gids = np.concatenate([gids, gids[old[extra]]])[alive]
            attributes = {k: np.concatenate([v, v[old[extra]]])[alive] for k, v in attributes.items()}
        seconds["seam"] = time.perf_counter() - t1
    return TiledMesh(positions, triangles, gids, attributes, n_meshed, n_seam, duplicates,
                     conflicts, seconds=seconds)


def _resolve_conflicts(triangles, tile_of_face):
    """Drop the faces by which two tiles meshed one border edge differently.

    Tiles estimate some per-station figures (beam spacing, noise, the angular grid) from their
    own points, so now and then two tiles cut the triangles along their border differently and
    an edge gets faces from both sides beyond the two a manifold allows. At every edge with more
    than two faces only the faces of the lowest-numbered tile there stay. Returns the kept
    triangles and the number dropped.
    """
    m = len(triangles)
    if m == 0:
        return triangles, 0
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]).astype(np.int64)
    e.sort(axis=1)
    code = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    face = np.tile(np.arange(m), 3)
    order = np.argsort(code, kind="stable")
    code, face = code[order], face[order]
    starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
    counts = np.diff(np.r_[starts, len(code)])
    bad = np.flatnonzero(counts > 2)
    if len(bad) == 0:
        return triangles, 0
    drop = np.zeros(m, bool)
    for g in bad:
        faces = face[starts[g]:starts[g] + counts[g]]
        tiles = tile_of_face[faces]
        drop[faces[tiles != tiles.min()]] = True
    return triangles[~drop], int(drop.sum())


def run_tiled(source, output_folder, tile_size: float, target_ratio: float = 1.0,
              margin: float = DEFAULT_MARGIN, mesh_options: dict | None = None, method: str = "quadric",
              progress=None, keep: bool = False, final: str = "global", resume: bool = False) -> TiledMesh:
    """The whole tiled job on this machine: split (unless ``source`` is a TileStore), tiles, stitch.

    source : ScanSet or TileStore. ``output_folder`` holds the tiles and results (removed
    afterwards unless ``keep``, or when ``source`` is a store made elsewhere).
    final : "global" or "seam", see :func:`stitch`.
    progress : callable(str) or None, one line per tile.
    resume : reuse the result files in ``output_folder/results`` that this same job made on
        these tiles (:func:`load_result`): a job stopped part way (a closed laptop, a killed
        process) goes on where it stopped. The results are deterministic, so the mesh is the
        same as an uninterrupted run's.
    """
    say = progress or (lambda message: None)
    t0 = time.perf_counter()
    folder = Path(output_folder)
    made = not isinstance(source, TileStore)
    store = split_scan_set(source, folder / "tiles", tile_size, margin) if made else source
    split_seconds = time.perf_counter() - t0
    results = []
    fingerprint = job_fingerprint(store.folder, target_ratio, mesh_options, method, final) if resume else ""
    for k, key in enumerate(store.keys()):
        r = load_result(store.folder, key, fingerprint, folder / "results") if resume else None
        reused = r is not None
        if r is None:
            r = process_tile(store.folder, key, target_ratio, mesh_options, folder / "results", method, final)
        results.append(r)
        say(f"tile {k + 1}/{len(store.counts)} {tile_name(key)}: {r.n_points:,} points -> "
            f"{r.n_meshed:,} -> {r.n_faces:,} faces "
            + (f"(reused, made in {r.seconds:.1f} s)" if reused else f"({r.seconds:.1f} s)"))
    mesh = stitch([r.path for r in results], target_ratio, method, final=final)
    mesh.tiles = results
    mesh.seconds["split"] = split_seconds
    mesh.seconds["tiles"] = sum(r.seconds for r in results)
    if made and not keep:
        shutil.rmtree(folder / "tiles", ignore_errors=True)
    if not keep:
        shutil.rmtree(folder / "results", ignore_errors=True)
    return mesh


# --------------------------------------------------------------------------- sources and the command

def stream_demo(n_points: int, seed: int | None = None, stations=None):
    """The demo scan of :func:`addon.core.demo.simulate_demo` in chunks, never whole in memory.

    Yields ScanSets of one block of scanner columns each (one station, its grid indices, poses);
    their concatenation is exactly ``simulate_demo(n_points, seed, stations).scan_set`` (the same
    blocks, in the same order, from the same random streams), so a 100 M-point demo scan can be
    tiled in the memory of one block.
    """
    from . import demo
    from .scanner import _returns, build_grid, cast_rays

    seed = demo.DEFAULT_SEED if seed is None else seed
    stations = list(stations or demo.DEFAULT_STATIONS)
    site = demo.ground_truth()
    settings = demo.demo_settings(n_points, stations)
    azimuths, elevations = settings.grid()
    grid = build_grid(np.asarray(site.positions, np.float64), np.asarray(site.triangles, np.int64))
    normals = np.cross(grid.e1, grid.e2)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    light = np.array((0.3, -0.2, 1.0))
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.abs(normals @ light)
    base_rgb = np.asarray(site.colors()).astype(np.float32) * shade[:, None].astype(np.float32)
    reflectivity = np.asarray(site.reflectivity(), np.float64)
    n_rows, n_cols = len(elevations), len(azimuths)
    block = max(1, 400_000 // n_rows)            # as simulate_scans: the same random draws
    for k, station in enumerate(stations):
        pose = station.pose()
        origin = pose[:3, 3]
        rng = np.random.default_rng([seed, k])
        for c0 in range(0, n_cols, block):
            hit_t, hit_tri = cast_rays(grid, origin, pose[:3, :3], azimuths[c0:c0 + block], elevations,
                                       t_min=1e-6, t_max=settings.max_range + 1.0)
            measured, _, _, rgb, intensity, cells = _returns(
                hit_t, hit_tri, c0, n_rows, n_cols, origin, pose, azimuths, elevations, normals,
                reflectivity, base_rgb, settings, rng)
            yield ScanSet(measured, rgb, intensity, None,
                          [Scan(station.name, pose, origin.copy(), 0, len(measured), (n_rows, n_cols), cells)],
                          "scanreel demo theatre")


def split_demo(n_points: int, folder, tile_size: float, margin: float = DEFAULT_MARGIN,
               seed: int | None = None) -> TileStore:
    """Stream the ``n_points`` demo scan (:func:`stream_demo`) straight into tiles."""
    from . import demo

    site = demo.ground_truth()
    lo, hi = site.positions.min(axis=0), site.positions.max(axis=0)
    writer = TileWriter(folder, TileGrid.covering(lo, hi, tile_size), margin, f"demo:{n_points}")
    for chunk in stream_demo(n_points, seed):
        writer.add(chunk)
    return writer.close()
