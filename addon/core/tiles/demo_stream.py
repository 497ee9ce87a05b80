"""The demo theatre streamed in chunks (:func:`stream_demo`) and straight into tiles
(:func:`split_demo`), so a 100 M-point demo scan is tiled in the memory of one block of columns."""

from __future__ import annotations

import numpy as np

from ..scanset import Scan, ScanSet
from .store import DEFAULT_MARGIN, TileGrid, TileStore, TileWriter


def stream_demo(n_points: int, seed: int | None = None, stations=None):
    """The demo scan of :func:`addon.core.demo.simulate_demo` in chunks, never whole in memory.

    Yields ScanSets of one block of scanner columns each (one station, its grid indices, poses);
    their concatenation is exactly ``simulate_demo(n_points, seed, stations).scan_set`` (the same
    blocks, in the same order, from the same random streams), so a 100 M-point demo scan can be
    tiled in the memory of one block.
    """
    from .. import demo
    from ..scanner import _returns, build_grid, cast_rays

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
    from .. import demo

    site = demo.ground_truth()
    lo, hi = site.positions.min(axis=0), site.positions.max(axis=0)
    writer = TileWriter(folder, TileGrid.covering(lo, hi, tile_size), margin, f"demo:{n_points}")
    for chunk in stream_demo(n_points, seed):
        writer.add(chunk)
    return writer.close()
