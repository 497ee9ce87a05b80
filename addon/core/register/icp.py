"""Point-to-plane ICP (Chen & Medioni 1992) with trimming and Tukey weights."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .. import spatial_grid
from ..scanset import transform_points
from .poses import _exp_pose


# --------------------------------------------------------------------------------------------
# 4. Point-to-plane ICP


@dataclass
class IcpResult:
    """Outcome of :func:`icp_point_to_plane`.

    Attributes
    ----------
    pose : (4, 4) float64
        Source -> target pose found (includes the initial pose).
    rms_before, rms_after : float
        RMS point-to-point distance of the correspondences within ``max_distance`` at the initial
        and at the final pose (metres; the measure Open3D's ``inlier_rmse`` reports).
    plane_rms_before, plane_rms_after : float
        Weighted RMS point-to-plane residual of the kept correspondences at the first and the
        last step (metres): what alignment changes, where point distances also hold the spacing.
    overlap_before, overlap_after : float
        Fraction of source points with a target point within ``max_distance``.
    n_pairs : int
        Correspondences used in the last step.
    iterations : int
    converged : bool
    information : (6, 6) float64
        ``sum w a a^T / s^2`` of the last step, for (rotation vector, translation) perturbations
        applied on the left in the target frame: the pose graph's weight for this pair.
    """

    pose: np.ndarray
    rms_before: float
    rms_after: float
    plane_rms_before: float
    plane_rms_after: float
    overlap_before: float
    overlap_after: float
    n_pairs: int
    iterations: int
    converged: bool
    information: np.ndarray


def icp_point_to_plane(source, target_index: "spatial_grid.PointIndex", target_normals, init=None, *,
                       max_distance: float, iterations: int = 30, trim: float = 0.1,
                       robust: bool = True, tolerance: float = 1e-6, source_normals=None,
                       max_angle: float = 45.0) -> IcpResult:
    """Point-to-plane ICP of source points onto an indexed target with normals.

    Each step: nearest target point of every moved source point within ``max_distance``; drop
    the ``trim`` fraction with the largest distances (trimmed ICP); weight the rest by Tukey's
    biweight of the plane residual ``n . (p - q)`` with scale 4.685 x the residuals' robust
    sigma (1.4826 MAD, at least a micrometre); with ``source_normals``, also drop pairs whose
    normals (the source's turned by the current pose) differ by more than ``max_angle``
    (unoriented: a wall seen edge-on, the other side of a thin part, a fold); solve the 6 x 6
    linearised normal equations for a
    small motion ``(omega, t)`` and apply it on the left. Stops after ``iterations`` steps or
    once the step moves points by less than ``tolerance`` (relative to the cloud's size).

    Parameters
    ----------
    source : (n, 3) float
        Points to move (in their own frame).
    target_index : spatial_grid.PointIndex
        Target points, indexed for searches up to ``max_distance``.
    target_normals : (m, 3) float
        Unit normals of the target points (caller's order); zero rows are skipped.
    init : (4, 4) float, optional
        Starting source -> target pose (identity by default).
    max_distance : float
        Correspondence distance (metres).
    iterations : int
        Step limit (as Open3D's ``max_iteration``).
    trim : float in [0, 0.5)
        Fraction of correspondences dropped each step.
    robust : bool
        Tukey weights (False: plain least squares on the trimmed pairs, as Open3D's default).
    source_normals : (n, 3) float, optional
        Unit normals of the source points (zero rows never pair).
    max_angle : float
        With ``source_normals``: the largest angle between paired normals, degrees.

    Returns
    -------
    IcpResult
    """
    source = np.ascontiguousarray(source, np.float64).reshape(-1, 3)
    target_normals = np.asarray(target_normals, np.float64)
    if source_normals is not None:
        source_normals = np.asarray(source_normals, np.float64).reshape(-1, 3)
        if len(source_normals) != len(source):
            raise ValueError(f"{len(source_normals)} source normals for {len(source)} source points")
    cos_limit = math.cos(math.radians(max_angle))
    pose = np.eye(4) if init is None else np.asarray(init, np.float64).copy()
    # Everything below works in the index's cell order, so a step touches no (n, 3) temporary
    # beyond the moved source: residuals and the 6 x 6 normal equations come from two fused
    # kernels (the numpy chain of gathers, crosses and products took a third of each step).
    target_sorted = target_index.sorted_points
    normals_sorted = np.ascontiguousarray(target_normals[target_index.grid.cell_items])
    turn_normals = np.zeros((0, 3)) if source_normals is None else np.ascontiguousarray(source_normals)
    size = float(np.ptp(source, axis=0).max()) if len(source) else 1.0
    rms_before = overlap_before = None
    information = np.zeros((6, 6))
    n_pairs = 0
    converged = False
    step = 0
    plane_rms = plane_rms_before = float("nan")
    for step in range(1, iterations + 1):
        moved = transform_points(pose, source)
        slot, d2 = spatial_grid.nearest_slots(target_index, moved, max_distance)
        if rms_before is None:
            found = slot >= 0
            rms_before = float(np.sqrt(np.mean(d2[found]))) if found.any() else float("inf")
            overlap_before = float(found.mean()) if len(found) else 0.0
        residual = _plane_residuals(moved, target_sorted, normals_sorted, slot, turn_normals,
                                    np.ascontiguousarray(pose[:3, :3]), cos_limit)
        valid = ~np.isnan(residual)
        n_valid = int(np.count_nonzero(valid))
        if n_valid < 6:
            raise ValueError(f"ICP found only {n_valid} correspondences within "
                             f"{max_distance * 1000:.1f} mm"
                             + (f" with normals within {max_angle:g} deg" if source_normals is not None else "")
                             + ": the clouds do not overlap")
        max_d2 = np.inf
        if trim > 0 and n_valid > 20:
            max_d2 = float(np.quantile(d2[valid], 1.0 - trim))
            valid &= d2 <= max_d2
        sigma = max(1.4826 * float(np.median(np.abs(residual[valid]))), 1e-6)
        h, g, sum_w, sum_wr2, n_pairs = _normal_equations(moved, normals_sorted, slot, residual, d2, max_d2,
                                                          4.685 * sigma, bool(robust))
        plane_rms = float(np.sqrt(sum_wr2 / max(sum_w, 1e-300)))
        if step == 1:
            plane_rms_before = plane_rms
        information = h / (sigma * sigma)
        try:
            xi = -np.linalg.solve(h, g)
        except np.linalg.LinAlgError:
            xi = -np.linalg.lstsq(h, g, rcond=None)[0]
        pose = _exp_pose(xi) @ pose
        if np.linalg.norm(xi[:3]) * size + np.linalg.norm(xi[3:]) < tolerance * max(size, 1e-9):
            converged = True
            break
    moved = transform_points(pose, source)
    slot, d2 = spatial_grid.nearest_slots(target_index, moved, max_distance)
    found = slot >= 0
    rms_after = float(np.sqrt(np.mean(d2[found]))) if found.any() else float("inf")
    return IcpResult(pose, rms_before, rms_after, plane_rms_before, plane_rms, overlap_before,
                     float(found.mean()), int(n_pairs), step, converged, information)


@njit(cache=True, parallel=True)
def _plane_residuals(moved, target, normals, slot, source_normals, turn, cos_limit):
    """(n,) plane residual ``n_q . (p - q)`` of each moved source point and its nearest target
    point (slots in the index's order), NaN where there is no pair: no target within reach, a
    zero target normal, or (when ``source_normals`` has a row per point) normals, the source's
    turned by ``turn``, more than ``acos(cos_limit)`` apart."""
    n = len(moved)
    out = np.full(n, np.nan)
    check = len(source_normals) == n
    for i in prange(n):
        s = slot[i]
        if s < 0:
            continue
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        if nx * nx + ny * ny + nz * nz <= 0.5:
            continue
        if check:
            sx, sy, sz = source_normals[i, 0], source_normals[i, 1], source_normals[i, 2]
            mx = turn[0, 0] * sx + turn[0, 1] * sy + turn[0, 2] * sz
            my = turn[1, 0] * sx + turn[1, 1] * sy + turn[1, 2] * sz
            mz = turn[2, 0] * sx + turn[2, 1] * sy + turn[2, 2] * sz
            if abs(mx * nx + my * ny + mz * nz) < cos_limit:
                continue
        out[i] = nx * (moved[i, 0] - target[s, 0]) + ny * (moved[i, 1] - target[s, 1]) \
            + nz * (moved[i, 2] - target[s, 2])
    return out


@njit(cache=True)
def _normal_equations(moved, normals, slot, residual, d2, max_d2, scale, robust):
    """The linearised point-to-plane system of the pairs with a residual and ``d2 <= max_d2``.

    Row ``a = (p x n, n)``, weight 1 or Tukey's ``(1 - (r / scale)^2)^2`` (0 beyond ``scale``).
    Returns ``H = sum w a a^T`` (6, 6), ``g = sum w a r`` (6,), ``sum w``, ``sum w r^2`` and the
    number of pairs with a positive weight. One sequential pass (about 0.2 microseconds a pair;
    a parallel version with per-chunk sums measured 8 times slower on two cores).
    """
    n = len(moved)
    acc = np.zeros(30)
    a = np.empty(6)
    for i in range(n):
        r = residual[i]
        if r != r or d2[i] > max_d2:
            continue
        w = 1.0
        if robust:
            u = r / scale
            if abs(u) >= 1.0:
                continue
            w = (1.0 - u * u) ** 2
        s = slot[i]
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        px, py, pz = moved[i, 0], moved[i, 1], moved[i, 2]
        a[0] = py * nz - pz * ny
        a[1] = pz * nx - px * nz
        a[2] = px * ny - py * nx
        a[3] = nx
        a[4] = ny
        a[5] = nz
        k = 0
        for j in range(6):
            wa = w * a[j]
            for m in range(j, 6):
                acc[k] += wa * a[m]
                k += 1
            acc[21 + j] += wa * r
        acc[27] += w
        acc[28] += w * r * r
        acc[29] += 1.0
    h = np.empty((6, 6))
    k = 0
    for j in range(6):
        for m in range(j, 6):
            h[j, m] = acc[k]
            h[m, j] = acc[k]
            k += 1
    return h, acc[21:27].copy(), acc[27], acc[28], int(acc[29])
