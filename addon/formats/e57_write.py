"""ASTM E57 output through pye57 (libE57Format): one ``data3D`` scan per station, with its pose.

Points are written in each station's own frame (inverse of ``Scan.pose``) and the pose as the
scan's rotation quaternion (w, x, y, z) plus translation, so a reader that applies poses gets
the common frame back. Structured stations are written as their full range image: every grid
cell gets a record with ``rowIndex``/``columnIndex``, and cells without a return are flagged
``cartesianInvalidState = 2`` (as scanner software exports them), which keeps the grid size
exact. Intensity limits are written as 0..1, the scan set's own scale. pye57 stores coordinates
as float32 in the local frame: a few micrometres at the ranges of a room.

Reference: ASTM E2807-11, "Standard Specification for 3D Imaging Data Exchange, Version 1.0".
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..core.rotation import matrix_to_quaternion
from ..core.scanset import Scan, ScanSet
from .atomic import atomic_path


def _station_records(scan_set: ScanSet, scan: Scan, path: str) -> dict:
    """pye57 field arrays for one station (full grid with invalid cells for structured scans)."""
    sl = scan.slice
    pose = np.asarray(scan.pose, dtype=np.float64)
    rotation = pose[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6):
        raise ValueError(f"{path}: station {scan.name!r} pose is not a rigid rotation; E57 stores "
                         f"only rotation and translation")
    local = (scan_set.positions[sl] - pose[:3, 3]) @ rotation
    if scan.grid_shape is not None and scan.grid_index is not None:
        n_rows, n_cols = (int(v) for v in scan.grid_shape)
        if n_rows > 65536 or n_cols > 65536:
            raise ValueError(f"{path}: station {scan.name!r} grid {n_rows} x {n_cols} exceeds E57 "
                             f"16-bit row/column indices in pye57")
        cells = np.asarray(scan.grid_index, dtype=np.int64)
        if len(cells) and (cells.min() < 0 or cells.max() >= n_rows * n_cols):
            raise ValueError(f"{path}: station {scan.name!r} has grid indices outside {n_rows} x {n_cols}")
        if len(np.unique(cells)) != len(cells):
            raise ValueError(f"{path}: station {scan.name!r} has two points in one grid cell")
        n_cells = n_rows * n_cols
        row, col = np.divmod(np.arange(n_cells, dtype=np.int64), n_cols)
        # Invalid cells still need coordinates inside the declared per-axis bounds.
        xyz = np.empty((n_cells, 3))
        xyz[:] = local.min(0) if len(local) else 0.0
        xyz[cells] = local
        state = np.full(n_cells, 2, np.int8)
        state[cells] = 0
        data = {"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2],
                "rowIndex": row.astype(np.uint16), "columnIndex": col.astype(np.uint16),
                "cartesianInvalidState": state}
        place = cells
    else:
        n_cells = scan.n_points
        data = {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2]}
        place = np.arange(n_cells)
    if scan_set.intensity is not None:
        values = np.zeros(n_cells, np.float32)
        values[place] = scan_set.intensity[sl]
        data["intensity"] = values
    if scan_set.colors is not None:
        rgb = np.zeros((n_cells, 3), np.uint8)
        rgb[place] = scan_set.colors[sl]
        data.update(colorRed=rgb[:, 0].copy(), colorGreen=rgb[:, 1].copy(), colorBlue=rgb[:, 2].copy())
    return {k: np.ascontiguousarray(v) for k, v in data.items()}


def write_e57(path, scan_set: ScanSet) -> None:
    """Write a scan set as E57, one scan per :class:`Scan` (not modified).

    The file is written under a temporary name and renamed when complete
    (:mod:`addon.formats.atomic`), so a failure leaves no file behind.

    Raises
    ------
    ValueError
        Empty scan set, a non-rigid pose, grid indices out of range or repeated.
    """
    import pye57

    path = str(path)
    scan_set.validate()
    if scan_set.n_points == 0:
        raise ValueError(f"{path}: nothing to write, the scan set has no points")
    scans = scan_set.scans or [Scan("scan", np.eye(4), np.zeros(3), 0, scan_set.n_points)]
    records = [_station_records(scan_set, scan, path) for scan in scans]   # validate before writing
    with atomic_path(path) as tmp_path:
        writer = pye57.E57(tmp_path, mode="w")
        try:
            for scan, data in zip(scans, records):
                points = scan_set.positions[scan.slice]
                lo = points.min(0) if len(points) else np.zeros(3)
                hi = points.max(0) if len(points) else np.zeros(3)
                pose = np.asarray(scan.pose, dtype=np.float64)
                header = SimpleNamespace(
                    name=scan.name, rotation=matrix_to_quaternion(pose[:3, :3]),
                    translation=pose[:3, 3].copy(), intensityMinimum=0.0, intensityMaximum=1.0,
                    xMinimum=lo[0], yMinimum=lo[1], zMinimum=lo[2],
                    xMaximum=hi[0], yMaximum=hi[1], zMaximum=hi[2])
                writer.write_scan_raw(data, scan_header=header)
        finally:
            writer.close()
