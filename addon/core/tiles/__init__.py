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
vertex; faces repeated by two tiles are dropped (counted in the report). The stitched mesh is
then simplified to the target (``final="global"``), or only its seam band, the faces within
``SEAM_RINGS`` rings of a border vertex, with every other vertex locked (``final="seam"``), so
the seams reach the same density as the tiles. The output has the form of
:func:`addon.core.reconstruct.reconstruct`'s: positions, triangles, ``birth_vertex`` (indices into
the input points), colours and intensity.

:func:`run_tiled` is the whole job on one machine; :mod:`addon.core.tiles_dask` runs the same
:func:`process_tile` calls as Dask tasks. ``python -m addon.formats.tiled INPUT OUTPUT.ply``
(:mod:`addon.formats.tiled`) is the command line (see ``--help``).

Peak memory is about one tile's meshing and simplification plus the simplified output: choose
``tile_size`` so that a tile holds a few million points.

The package: :mod:`.store` (the grid, the tile files, the split), :mod:`.job` (one tile's work,
the stitch, the whole job with resume), :mod:`.demo_stream` (the demo scan streamed into tiles) and
:mod:`.seams` (the seam check of a tiled mesh against its grid). The names below are re-exported,
so ``from addon.core.tiles import X`` is the one import callers need.

Tile files (``folder/tile_IX_IY/``): ``positions.f64`` (k, 3), ``gid.i64`` (k,) global point
index, ``station.i32`` (k,), ``grid.i64`` (k,) grid cell (-1 when unstructured), ``colors.u8``
(k, 3) and ``intensity.f32`` (k,) when the scan has them; ``folder/manifest.json`` holds the grid,
the stations (name, pose, origin, grid shape) and the point counts.
"""

from .demo_stream import split_demo, stream_demo
from .job import (GLOBAL_FACTOR, SEAM_RINGS, TiledMesh, TileResult, job_fingerprint, load_result, process_tile,
                  result_path, run_tiled, stitch)
from .seams import BAND_EDGES, RegionStats, SeamReport, border_distance, control_grid, seam_check
from .store import (CROP_HALO, DEFAULT_MARGIN, MANIFEST, TileGrid, TileStore, TileWriter, crop_grid, source_stat,
                    split_scan_set, tile_name)

__all__ = ["BAND_EDGES", "CROP_HALO", "DEFAULT_MARGIN", "GLOBAL_FACTOR", "MANIFEST", "RegionStats",
           "SEAM_RINGS", "SeamReport", "TileGrid", "TileResult", "TileStore", "TileWriter",
           "TiledMesh", "border_distance", "control_grid", "crop_grid", "job_fingerprint", "load_result",
           "process_tile", "result_path", "run_tiled", "seam_check", "source_stat", "split_demo",
           "split_scan_set", "stitch", "stream_demo", "tile_name"]
