"""Per-station preparation: the angular grid of a range image, the denoising hand-off
(planes, normals, noise per point), pose checks, smoothing on an image or on neighbour lists."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import denoise as dn
from ..scanset import Scan
from .options import UNSTRUCTURED_NEIGHBOURS


@dataclass
class AngularGrid:
    """The beam directions of a structured station as a regular panorama.

    Column ``j`` looks at azimuth ``az0 + j * step_az`` and row ``i`` at elevation
    ``el0 + i * step_el`` (radians) in the station frame (``rotation`` (3, 3) local -> common,
    ``origin`` (3,)); ``wrap``: the columns cover a full turn.
    """

    origin: np.ndarray
    rotation: np.ndarray
    az0: float
    step_az: float
    el0: float
    step_el: float
    rows: int
    cols: int
    wrap: bool


def fit_angular_grid(points: np.ndarray, scan: Scan, max_error: float = 0.25) -> AngularGrid | None:
    """Fit a regular panorama to a structured station's beams, or None if it is not one.

    Parameters
    ----------
    points : (k, 3) float
        The station's points, common frame.
    scan : Scan
        With ``grid_shape`` and ``grid_index``.
    max_error : float
        Largest 99th-percentile deviation of a beam from its fitted pixel, in pixels.

    Returns
    -------
    AngularGrid or None
        None when the station has no grid, too few points, or its beams do not follow a
        regular azimuth/elevation grid (a line scanner, a re-gridded file).
    """
    if scan.grid_shape is None or scan.grid_index is None or len(points) < 16:
        return None
    rows, cols = (int(v) for v in scan.grid_shape)
    origin = np.asarray(scan.origin, dtype=np.float64)
    rotation = np.asarray(scan.pose, dtype=np.float64)[:3, :3]
    pick = np.arange(0, len(points), max(1, len(points) // 200_000))
    local = (np.asarray(points, np.float64)[pick] - origin) @ rotation
    flat = np.hypot(local[:, 0], local[:, 1])
    ok = (flat > 0) | (local[:, 2] != 0)
    if ok.sum() < 16:
        return None
    local, flat, pick = local[ok], flat[ok], pick[ok]
    az = np.arctan2(local[:, 1], local[:, 0])
    el = np.arctan2(local[:, 2], flat)
    row = np.asarray(scan.grid_index, np.int64)[pick] // cols
    col = np.asarray(scan.grid_index, np.int64)[pick] % cols
    if np.ptp(row) < 1 or np.ptp(col) < 1:
        return None
    a_row = np.column_stack([np.ones(len(row)), row])
    e0, step_el = np.linalg.lstsq(a_row, el, rcond=None)[0]
    # azimuth wraps: estimate the step from the median wrapped slope against a reference
    # beam, then the start as the circular mean of what is left
    ref = np.argmin(np.abs(col - np.median(col)))
    dcol = col - col[ref]
    use = np.abs(dcol) > 0
    slopes = np.remainder(az[use] - az[ref] + np.pi, 2 * np.pi) - np.pi
    if not use.any():
        return None
    # only nearby columns: their wrapped difference is unambiguous
    near = np.abs(dcol[use]) <= max(2, cols // 8)
    if not near.any():
        return None
    step_az = float(np.median(slopes[near] / dcol[use][near]))
    if step_az == 0 or step_el == 0:
        return None
    rest = az - step_az * col
    a0 = math.atan2(float(np.sin(rest).mean()), float(np.cos(rest).mean()))
    err_az = np.abs(np.remainder(az - (a0 + step_az * col) + np.pi, 2 * np.pi) - np.pi) / abs(step_az)
    err_el = np.abs(el - (e0 + step_el * row)) / abs(step_el)
    # beams near the poles have an ill-defined azimuth
    polar = np.abs(el) > math.radians(85.0)
    if np.percentile(err_el, 99) > max_error or np.percentile(err_az[~polar], 99) > max_error:
        return None
    wrap = abs(abs(step_az) * cols - 2 * math.pi) < 1.5 * abs(step_az)
    return AngularGrid(origin, rotation, float(a0), float(step_az), float(e0), float(step_el),
                       rows, cols, bool(wrap))


def smooth_on_image(values: np.ndarray, valid: np.ndarray, image: np.ndarray, half: int) -> np.ndarray:
    """Box mean of per-point ``values`` (k,) over ``valid`` (k,) points in a (2 half + 1)^2 window.

    ``image`` (rows, columns) int32 holds point indices (-1: empty). Returns (k,) float64; a
    point with no valid neighbour keeps its value. Summed-area tables: O(pixels).
    """
    rows, cols = image.shape
    have = image >= 0
    idx = np.where(have, image, 0)
    ok = have & valid[idx]
    grid = np.where(ok, values[idx], 0.0)

    def box(a):
        s = np.zeros((rows + 1, cols + 1))
        s[1:, 1:] = a.cumsum(0).cumsum(1)
        r0 = np.clip(np.arange(rows) - half, 0, rows)
        r1 = np.clip(np.arange(rows) + half + 1, 0, rows)
        c0 = np.clip(np.arange(cols) - half, 0, cols)
        c1 = np.clip(np.arange(cols) + half + 1, 0, cols)
        return (s[r1][:, c1] - s[r0][:, c1] - s[r1][:, c0] + s[r0][:, c0])

    total = box(grid)
    count = box(ok.astype(np.float64))
    out = np.array(values, dtype=np.float64, copy=True)
    mean = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    put = have & (count > 0)
    out[image[put]] = mean[put]
    return out


def check_pose(scan: Scan, where: str = "scan") -> None:
    """ValueError unless the station's pose is a finite rigid transform and its origin finite."""
    pose = np.asarray(scan.pose, dtype=np.float64)
    origin = np.asarray(scan.origin, dtype=np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all() or origin.shape != (3,) \
            or not np.isfinite(origin).all():
        raise ValueError(f"{where}: station {scan.name!r}: the pose or origin is not finite "
                         f"(pose shape {pose.shape}); fix the registration first")
    rotation = pose[:3, :3]
    error = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if error > 1e-4 or np.linalg.det(rotation) < 0:
        raise ValueError(f"{where}: station {scan.name!r}: the pose is not a rotation "
                         f"(|R^T R - I| = {error:.2g}, det {np.linalg.det(rotation):.3g})")


def _origin_known(points, origin) -> bool:
    """Whether a station's origin is a scanner position: PTS, XYZ and LAS give none (zeros)."""
    if np.any(np.asarray(origin) != 0.0):
        return True
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.1 * (high - low)
    return bool(((origin >= low - pad) & (origin <= high + pad)).all())


def _station_parts(scan_set, positions, scan, half):
    """Denoise one station: (StationFit or None, AngularGrid or None, image or None, lists or None).

    Structured stations are fitted in their range image; unstructured ones through their
    ``UNSTRUCTURED_NEIGHBOURS`` nearest points (``lists``: CSR offsets and neighbours), when
    their scanner position is known (beams need an origin).
    """
    points = positions[scan.start:scan.stop]
    origin = np.asarray(scan.origin, np.float64)
    structured = scan.grid_shape is not None and scan.grid_index is not None
    if structured:
        image = dn.range_image(scan.grid_shape, scan.grid_index, len(points))
        grid = fit_angular_grid(points, scan)
        wrap = grid.wrap if grid is not None else False
        fit = dn.denoise_grid(points, origin, image, half=half, wrap=wrap)
        return fit, grid, image, None
    if half <= 0 or len(points) < 8:
        return None, None, None, None
    if not _origin_known(points, origin):
        raise ValueError("no scanner position (origin 0 outside its points), so no beams to "
                         "denoise along")
    lists = dn.neighbour_lists(points, k=UNSTRUCTURED_NEIGHBOURS)
    return dn.denoise_points(points, origin, *lists), None, None, lists


def smooth_on_lists(values, valid, offsets, neighbours):
    """Mean of per-point ``values`` (k,) over the ``valid`` ones among each point's neighbours.

    The unstructured counterpart of :func:`smooth_on_image` (CSR lists as from
    :func:`addon.core.denoise.neighbour_lists`); a point with no valid neighbour keeps its value.
    """
    values = np.asarray(values, np.float64)
    ok = np.asarray(valid, bool)[neighbours]
    owner = np.repeat(np.arange(len(values)), np.diff(offsets))
    total = np.bincount(owner, np.where(ok, values[neighbours], 0.0), minlength=len(values))
    count = np.bincount(owner, ok.astype(np.float64), minlength=len(values))
    return np.where(count > 0, total / np.maximum(count, 1.0), values)
