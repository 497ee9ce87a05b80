"""The tile store: an x/y grid of square cells (:class:`TileGrid`) and the points of each cell plus
an overlap margin, spilled to flat binary files in a folder (:class:`TileWriter`) and read back one
tile at a time (:class:`TileStore`), so the whole scan is never in memory at once.

Tile files (``folder/tile_IX_IY/``): ``positions.f64`` (k, 3), ``gid.i64`` (k,) global point
index, ``station.i32`` (k,), ``grid.i64`` (k,) grid cell (-1 when unstructured), ``colors.u8``
(k, 3) and ``intensity.f32`` (k,) when the scan has them; ``folder/manifest.json`` holds the grid,
the stations (name, pose, origin, grid shape) and the point counts.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..scanset import Scan, ScanSet

#: Default overlap margin in metres: wider than the fusion's denoising window, its dropout
#: holes (24 border edges) and its overlap test at the demo's point spacing, so that a tile
#: meshes the triangles along its cell border exactly as its neighbour does.
DEFAULT_MARGIN = 1.0
MANIFEST = "manifest.json"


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
        self.up_axis = "Z"               # the file axis turned up (a chunk's metadata says)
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
        from ..scanmesh import check_scan_positions

        positions = check_scan_positions(chunk)
        self.up_axis = (chunk.metadata or {}).get("up_axis", self.up_axis)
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
                    "up_axis": self.up_axis,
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
    from ..scanmesh import check_scan_positions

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
