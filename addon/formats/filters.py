"""Point filters applied after reading (subsampling, crop box, range) and the recentring offset.

All work on a :class:`~addon.core.scanset.ScanSet` through boolean masks and
:meth:`ScanSet.subset`, so stations, grid indices and attributes stay aligned.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.scanset import ScanSet


@njit(cache=True, nogil=True)
def _bbox_kernel(positions):
    lo = positions[0].copy()
    hi = positions[0].copy()
    for i in range(1, positions.shape[0]):
        for k in range(3):
            v = positions[i, k]
            if v < lo[k]:
                lo[k] = v
            elif v > hi[k]:
                hi[k] = v
    return lo, hi


@njit(cache=True, nogil=True)
def _recentre_kernel(positions, offset, out):
    for i in range(positions.shape[0]):
        for k in range(3):
            out[i, k] = positions[i, k] - offset[k]


def bounding_box(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (3,) float64, of (n, 3) positions in one pass (numpy's axis-0 min/max on
    an (n, 3) array is several times slower)."""
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if len(positions) == 0:
        return np.zeros(3), np.zeros(3)
    return _bbox_kernel(positions)


def recentred_float32(positions: np.ndarray, offset) -> np.ndarray:
    """``positions - offset`` computed in float64 and stored as (n, 3) float32 in one pass.

    Subtracting first is what keeps millimetres at 10^7 m; the single pass avoids a float64
    temporary the size of the input.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    out = np.empty(positions.shape, np.float32)
    _recentre_kernel(positions, np.asarray(offset, np.float64), out)
    return out


def every_nth_mask(scan_set: ScanSet, n: int) -> np.ndarray:
    """(n_points,) bool keeping points 0, n, 2n, ... of each station."""
    keep = np.zeros(scan_set.n_points, bool)
    scans = scan_set.scans or []
    if not scans:
        keep[::n] = True
        return keep
    for scan in scans:
        keep[scan.start:scan.stop:n] = True
    return keep


def voxel_mask(positions: np.ndarray, size: float) -> np.ndarray:
    """(n,) bool keeping the first point (file order) in every cube of edge ``size``."""
    if len(positions) == 0:
        return np.zeros(0, bool)
    cells = np.floor((positions - positions.min(axis=0)) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) < 2.0 ** 62:
        keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        _, first = np.unique(keys, return_index=True)
    else:
        _, first = np.unique(cells, axis=0, return_index=True)
    keep = np.zeros(len(positions), bool)
    keep[first] = True
    return keep


def apply_options(scan_set: ScanSet, *, every_nth=None, random_fraction=None, voxel_size=None,
                  crop_min=None, crop_max=None, max_range=None, seed=0, up_axis=None) -> ScanSet:
    """Return ``scan_set`` filtered by the given options (unchanged when none apply).

    Order: the up axis first (the crop box is in the turned frame), range and crop next (they
    are geometric), then every-nth, random and voxel subsampling of what is left. See
    :func:`addon.formats.read` for the meaning of each.
    """
    if up_axis is not None:
        from ..core.up_axis import rotate_up

        scan_set = rotate_up(scan_set, up_axis)
    keep = None

    def combine(mask):
        nonlocal keep
        keep = mask if keep is None else keep & mask

    if max_range is not None:
        if max_range <= 0:
            raise ValueError(f"max_range must be positive, got {max_range}")
        mask = np.ones(scan_set.n_points, bool)
        for scan in scan_set.scans:
            d = scan_set.positions[scan.slice] - np.asarray(scan.origin, np.float64)
            mask[scan.slice] = np.einsum("ij,ij->i", d, d) <= float(max_range) ** 2
        combine(mask)
    if crop_min is not None or crop_max is not None:
        lo = np.full(3, -np.inf) if crop_min is None else np.asarray(crop_min, np.float64)
        hi = np.full(3, np.inf) if crop_max is None else np.asarray(crop_max, np.float64)
        if np.any(lo > hi):
            raise ValueError(f"crop box is empty: min {lo.tolist()} > max {hi.tolist()}")
        p = scan_set.positions
        combine(np.all((p >= lo) & (p <= hi), axis=1))
    if keep is not None:
        scan_set = scan_set.subset(keep)
        keep = None
    if every_nth is not None and int(every_nth) != 1:
        if int(every_nth) < 1:
            raise ValueError(f"every_nth must be at least 1, got {every_nth}")
        combine(every_nth_mask(scan_set, int(every_nth)))
    if random_fraction is not None and random_fraction < 1.0:
        if not 0.0 < random_fraction <= 1.0:
            raise ValueError(f"random_fraction must be in (0, 1], got {random_fraction}")
        rng = np.random.default_rng(seed)
        combine(rng.random(scan_set.n_points) < float(random_fraction))
    if keep is not None:
        scan_set = scan_set.subset(keep)
        keep = None
    if voxel_size is not None and voxel_size > 0:
        scan_set = scan_set.subset(voxel_mask(scan_set.positions, float(voxel_size)))
    return scan_set


def recentre_offset(positions: np.ndarray, step: float = 1.0) -> np.ndarray:
    """A round offset to subtract before float32: the bbox minimum floored to ``step``.

    Near 10^7 m float32 spacing is 1 m, so survey coordinates must be moved near the origin
    before Blender stores them. Flooring to a round number keeps the offset readable and exact
    in float64. Coordinates already within 1 km of the origin get a zero offset.

    Returns
    -------
    (3,) float64
    """
    positions = np.asarray(positions, dtype=np.float64)
    if len(positions) == 0:
        return np.zeros(3)
    lo, hi = bounding_box(positions)
    if np.all(np.abs(lo) < 1000.0) and np.all(np.abs(hi) < 1000.0):
        return np.zeros(3)
    return np.floor(lo / step) * step
