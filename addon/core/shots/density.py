"""Point density of a scan: its dense part (what shots frame), the square of surface each point
stands for, and per-voxel surface normals. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def _voxel_counts(points, voxel: float):
    """(n,) how many of ``points`` (n, 3) share each point's voxel of side ``voxel``."""
    keys = np.floor((points - points.min(0)) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return counts[inverse.ravel()]


VOXELS_PER_AXIS = 40    # density voxels along the longest side of a scan (core, footprints, normals)


def voxel_side(lo, hi, per_axis: int = VOXELS_PER_AXIS) -> float:
    """The density voxel of a scan whose box is ``lo``..``hi`` (3,)."""
    return max(float(np.max(np.asarray(hi, np.float64) - np.asarray(lo, np.float64))) / per_axis, 1e-9)


def _voxel_side(points, per_axis: int = VOXELS_PER_AXIS) -> float:
    size = np.ptp(points, axis=0) if len(points) else np.zeros(3)
    # a hair over size / per_axis: the far face of the box falls in the last voxel, not in a
    # layer of its own that would hold a lone line of points
    return max(float(size.max()) * (1 + 1e-6) / per_axis, 1e-9)


def _voxel_components(keys) -> np.ndarray:
    """(v,) component label of each occupied voxel (v, 3) int64 keys, 26-connected."""
    dims = keys.max(0) + 3
    lin = ((keys[:, 0] + 1) * dims[1] + keys[:, 1] + 1) * dims[2] + keys[:, 2] + 1
    order = np.argsort(lin)
    lin_sorted = lin[order]
    label = np.arange(len(keys))
    pairs = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (dx, dy, dz) <= (0, 0, 0):
                    continue            # each neighbour pair once
                q = lin + (dx * dims[1] + dy) * dims[2] + dz
                j = np.clip(np.searchsorted(lin_sorted, q), 0, len(lin) - 1)
                hit = lin_sorted[j] == q
                pairs.append(np.stack([np.flatnonzero(hit), order[j[hit]]], 1))
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), np.int64)
    # min-label propagation with pointer jumping until no label changes
    while True:
        lo = np.minimum(label[pairs[:, 0]], label[pairs[:, 1]])
        new = label.copy()
        np.minimum.at(new, pairs[:, 0], lo)
        np.minimum.at(new, pairs[:, 1], lo)
        new = new[new]
        if np.array_equal(new, label):
            return label
        label = new


def dense_core(points, per_axis: int = VOXELS_PER_AXIS, floor: float = 0.1, share: float = 0.2) -> np.ndarray:
    """(n,) bool: the points in the dense part of a scan, the subject that shots frame.

    The box is cut into voxels (``per_axis`` along its longest side). Kept are the points in
    connected groups of occupied voxels that hold at least ``share`` of the points (always the
    largest group), and of those the ones whose voxel holds at least ``floor`` times the typical
    (point-weighted median) voxel count. A scan's scattered fragments -- far ceiling patches seen
    at grazing angles, a second station's sliver 40 m away -- drop out, the subject stays.
    Never fewer than a third of the points.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 8:
        return np.ones(len(points), bool)
    voxel = _voxel_side(points, per_axis)
    keys = np.floor((points - points.min(0)) / voxel).astype(np.int64)
    cells, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    comp = _voxel_components(cells)
    comp_points = np.bincount(comp, weights=counts, minlength=len(cells))
    big = (comp_points >= share * len(points)) | (comp_points == comp_points.max())
    per_point = counts[inverse]
    keep = big[comp[inverse]] & (per_point >= floor * np.median(per_point))
    if keep.sum() < len(points) / 3:
        keep = big[comp[inverse]]
    return keep


def point_footprints(points, per_axis: int = VOXELS_PER_AXIS, voxel: float | None = None) -> np.ndarray:
    """(n,) float64 the side (m) of the square of surface each point stands for.

    A scan samples surfaces: ``c`` points in a voxel of side ``v`` cover about ``v^2`` of
    surface, so each stands for a square of side ``v / sqrt(c)`` (a lone point: the whole
    voxel). What a mesh of the points, or their discs, fills in a frame is then the union of
    those squares seen from the camera. ``voxel``: the side to use (default: the box's longest
    side over ``per_axis``).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0)
    v = _voxel_side(points, per_axis) if voxel is None else float(voxel)
    return v / np.sqrt(_voxel_counts(points, v))


def point_normals(points, per_axis: int = VOXELS_PER_AXIS, flat: float = 0.1) -> np.ndarray:
    """(n, 3) float64 the normal of the plane through each point's voxel (the smallest axis of
    the voxel's point covariance), zero where fewer than 4 points share the voxel or they are
    not flat (smallest variance over ``flat`` times the middle one: a line, a blob)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.zeros_like(points)
    if len(points) < 4:
        return out
    v = _voxel_side(points, per_axis)
    keys = np.floor((points - points.min(0)) / v).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    rel = points - points.mean(0)
    mean = np.stack([np.bincount(inverse, rel[:, i]) for i in range(3)], 1) / counts[:, None]
    d = rel - mean[inverse]
    cov = np.empty((len(counts), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(inverse, d[:, i] * d[:, j]) / counts
    w, vec = np.linalg.eigh(cov)
    good = (counts >= 4) & (w[:, 0] <= flat * np.maximum(w[:, 1], 1e-30)) & (w[:, 1] > 0)
    normal = np.where(good[:, None], vec[:, :, 0], 0.0)
    return normal[inverse]
