"""Point-to-plane ICP (Chen & Medioni 1992) with trimming and Tukey weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
                       robust: bool = True, tolerance: float = 1e-6) -> IcpResult:
    """Point-to-plane ICP of source points onto an indexed target with normals.

    Each step: nearest target point of every moved source point within ``max_distance``; drop
    the ``trim`` fraction with the largest distances (trimmed ICP); weight the rest by Tukey's
    biweight of the plane residual ``n . (p - q)`` with scale 4.685 x the residuals' robust
    sigma (1.4826 MAD, at least a micrometre); solve the 6 x 6 linearised normal equations for a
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

    Returns
    -------
    IcpResult
    """
    source = np.ascontiguousarray(source, np.float64).reshape(-1, 3)
    target_normals = np.asarray(target_normals, np.float64)
    pose = np.eye(4) if init is None else np.asarray(init, np.float64).copy()
    target_points = target_index.sorted_points            # indexed copy; map rows through the grid
    target_rows = np.empty_like(target_points)
    target_rows[target_index.grid.cell_items] = target_points
    size = float(np.ptp(source, axis=0).max()) if len(source) else 1.0
    rms_before = overlap_before = None
    information = np.zeros((6, 6))
    n_pairs = 0
    converged = False
    step = 0
    plane_rms = plane_rms_before = float("nan")
    for step in range(1, iterations + 1):
        moved = transform_points(pose, source)
        nearest, distance = spatial_grid.nearest_points(target_index, moved, max_distance)
        found = nearest >= 0
        if rms_before is None:
            rms_before = float(np.sqrt(np.mean(distance[found] ** 2))) if found.any() else float("inf")
            overlap_before = float(found.mean()) if len(found) else 0.0
        normals = target_normals[nearest[found]]
        ok = np.einsum("ij,ij->i", normals, normals) > 0.5
        rows = np.flatnonzero(found)[ok]
        if len(rows) < 6:
            raise ValueError(f"ICP found only {len(rows)} correspondences within "
                             f"{max_distance * 1000:.1f} mm: the clouds do not overlap")
        p = moved[rows]
        q = target_rows[nearest[rows]]
        n = normals[ok]
        d = distance[rows]
        if trim > 0 and len(rows) > 20:
            keep = d <= np.quantile(d, 1.0 - trim)
            p, q, n = p[keep], q[keep], n[keep]
        residual = np.einsum("ij,ij->i", n, p - q)
        sigma = max(1.4826 * float(np.median(np.abs(residual))), 1e-6)
        if robust:
            c = 4.685 * sigma
            u = residual / c
            w = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        else:
            w = np.ones(len(residual))
        a = np.empty((len(p), 6))
        a[:, :3] = np.cross(p, n)
        a[:, 3:] = n
        aw = a * w[:, None]
        h = aw.T @ a
        g = aw.T @ residual
        n_pairs = int(np.count_nonzero(w))
        plane_rms = float(np.sqrt(np.sum(w * residual ** 2) / max(w.sum(), 1e-300)))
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
    _, distance = spatial_grid.nearest_points(target_index, moved, max_distance)
    found = np.isfinite(distance)
    rms_after = float(np.sqrt(np.mean(distance[found] ** 2))) if found.any() else float("inf")
    return IcpResult(pose, rms_before, rms_after, plane_rms_before, plane_rms, overlap_before,
                     float(found.mean()), n_pairs, step, converged, information)
