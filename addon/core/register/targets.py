"""Sphere targets: detection from bright returns and shape, centre fits with a covariance."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scanset import transform_points


# --------------------------------------------------------------------------------------------
# 1. Sphere targets


@dataclass
class Markers:
    """Sphere targets found in one station, in the coordinates of the points searched.

    Attributes
    ----------
    centres : (k, 3) float64
        Fitted sphere centres, the target with most points first.
    covariances : (k, 3, 3) float64
        Covariance of each centre from the fit (``s^2 (J^T J)^-1``, ``s`` the fit's RMS).
    counts : (k,) int64
        Points used by each fit.
    fit_rms : (k,) float64
        RMS of ``|p - c| - radius`` over those points (metres).
    radius : float
        The sphere radius searched for.
    rejected : list of str
        Bright groups that were not accepted, and why (for the report).
    """

    centres: np.ndarray
    covariances: np.ndarray
    counts: np.ndarray
    fit_rms: np.ndarray
    radius: float
    rejected: list = field(default_factory=list)

    def __len__(self) -> int:
        return int(len(self.centres))

    @property
    def sigmas(self) -> np.ndarray:
        """(k,) float64 3D standard error of each centre, ``sqrt(trace(covariance))`` (metres)."""
        return np.sqrt(np.maximum(np.trace(self.covariances, axis1=1, axis2=2), 0.0))

    def transformed(self, pose) -> "Markers":
        """The same targets after a rigid (4, 4) ``pose``."""
        r = np.asarray(pose, np.float64)[:3, :3]
        return Markers(transform_points(pose, self.centres), r @ self.covariances @ r.T,
                       self.counts, self.fit_rms, self.radius, list(self.rejected))


def find_markers(positions, intensity, radius: float, *, viewpoint=None, threshold: float = 0.8,
                 min_points: int = 6, max_markers: int = 64) -> Markers:
    """Detect sphere targets by their bright returns and their shape, and fit their centres.

    Bright points (``intensity > threshold``) are grouped around the brightest one left: every
    bright point within ``2.2 * radius`` of it (a sphere's visible cap is at most ``2 radius``
    across). Each group is fitted by :func:`fit_sphere`; a group is accepted as a target when

    * it has at least ``min_points`` points after outlier rejection,
    * the sphere fits it to better than ``0.15 * radius`` RMS and clearly better than a plane
      (RMS at most 0.7 of the plane's: a bright flat patch, a retro-reflective sign, is no
      sphere), and
    * its points span at least ``0.5 * radius`` (a speck of three returns fixes no centre).

    Parameters
    ----------
    positions : (n, 3) float
        The station's points (any frame; centres come back in the same one).
    intensity : (n,) float
        Return intensity, 0..1.
    radius : float
        Target sphere radius in metres.
    viewpoint : (3,) float, optional
        Scanner position in the same frame: the centre is then fitted on the far side of the
        cap. Without it both sides are tried and the better fit kept.
    threshold : float
        Intensity above which a return counts as bright.
    min_points : int
        Smallest accepted group.
    max_markers : int
        Stop after this many accepted targets.

    Returns
    -------
    Markers
    """
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"marker radius must be a positive length, got {radius!r}")
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    intensity = np.asarray(intensity, dtype=np.float64).reshape(-1)
    if len(intensity) != len(positions):
        raise ValueError(f"intensity has {len(intensity)} values for {len(positions)} points")
    bright_mask = intensity > threshold
    order = np.argsort(-intensity[bright_mask], kind="stable")
    bright = positions[bright_mask][order]
    centres, covariances, counts, rms_list, rejected = [], [], [], [], []
    remaining = np.ones(len(bright), bool)
    while remaining.any() and len(centres) < max_markers:
        seed_point = bright[np.argmax(remaining)]
        near = remaining & (np.sum((bright - seed_point) ** 2, axis=1) < (2.2 * radius) ** 2)
        remaining &= ~near
        group = bright[near]
        where = np.round(group.mean(0), 3).tolist()
        if len(group) < min_points:
            if len(group) >= 3:
                rejected.append(f"{len(group)} bright points near {where}: too few for a sphere")
            continue
        fit = fit_sphere(group, radius, viewpoint=viewpoint)
        centre, covariance, used, rms = fit
        spread = float(np.ptp(group[used], axis=0).max()) if used.sum() else 0.0
        plane_rms = _plane_rms(group[used])
        if used.sum() < min_points:
            rejected.append(f"{int(used.sum())} points near {where}: too few fit a sphere")
        elif rms > 0.15 * radius:
            rejected.append(f"group near {where}: sphere fit RMS {rms * 1000:.1f} mm, not a sphere")
        elif rms > 0.7 * plane_rms:
            rejected.append(f"group near {where}: flat (plane RMS {plane_rms * 1000:.1f} mm, "
                            f"sphere {rms * 1000:.1f} mm)")
        elif spread < 0.5 * radius:
            rejected.append(f"group near {where}: spans only {spread * 1000:.0f} mm")
        elif _other_radius(group[used], radius, rms) is not None:
            rejected.append(f"group near {where}: a sphere of radius "
                            f"{_other_radius(group[used], radius, rms) * 1000:.0f} mm, not "
                            f"{radius * 1000:.0f} mm")
        else:
            centres.append(centre)
            covariances.append(covariance)
            counts.append(int(used.sum()))
            rms_list.append(rms)
    order = np.argsort(-np.asarray(counts, np.int64), kind="stable")
    return Markers(np.asarray(centres, np.float64).reshape(-1, 3)[order],
                   np.asarray(covariances, np.float64).reshape(-1, 3, 3)[order],
                   np.asarray(counts, np.int64)[order], np.asarray(rms_list, np.float64)[order],
                   float(radius), rejected)


def _other_radius(points, radius, rms):
    """The radius of a freely fitted sphere when it fits clearly better and is clearly not
    ``radius`` (a ball of another size), else None. Algebraic fit (Pratt 1987 form)."""
    a = np.c_[2.0 * points, np.ones(len(points))]
    b = np.sum(points ** 2, axis=1)
    try:
        x, *_ = np.linalg.lstsq(a, b, rcond=None)
    except np.linalg.LinAlgError:
        return None
    centre = x[:3]
    r2 = x[3] + centre @ centre
    if not r2 > 0:
        return None
    free = math.sqrt(r2)
    free_rms = float(np.sqrt(np.mean((np.linalg.norm(points - centre, axis=1) - free) ** 2)))
    if not (0.6 * radius <= free <= 1.6 * radius) and free_rms < 0.7 * rms:
        return free
    return None


def _plane_rms(points) -> float:
    """RMS distance of (k, 3) points from their least-squares plane."""
    if len(points) < 3:
        return 0.0
    s = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return float(s[-1] / math.sqrt(len(points)))


def fit_sphere(points, radius: float, *, viewpoint=None, iterations: int = 30):
    """Centre of a sphere of known radius through a visible cap, with its covariance.

    Gauss-Newton on ``sum (|p - c| - radius)^2``, started a radius behind the cap along its
    thinnest principal axis. A scanner sees only the side facing it, so with ``viewpoint`` the
    start is on the side away from it; without, both sides are fitted and the better kept.
    Points whose residual exceeds 3 robust sigmas (and 2 mm) are dropped and the fit repeated
    once.

    Parameters
    ----------
    points : (k, 3) float, k >= 4
    radius : float
    viewpoint : (3,) float, optional

    Returns
    -------
    centre : (3,) float64
    covariance : (3, 3) float64
        ``s^2 (J^T J)^-1`` with ``s^2`` the residual variance (k - 3 degrees of freedom).
    used : (k,) bool
        Points kept after outlier rejection.
    rms : float
        RMS residual of the kept points.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    used = np.ones(len(points), bool)
    centroid = points.mean(0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    axis = vt[-1]
    if viewpoint is not None:
        away = centroid - np.asarray(viewpoint, np.float64)
        sides = (1.0 if axis @ away >= 0 else -1.0,)
    else:
        sides = (1.0, -1.0)
    best = None
    for side in sides:
        centre = centroid + side * axis * radius * 0.7
        keep = used.copy()
        for round_ in range(2):
            centre = _gauss_newton_sphere(points[keep], radius, centre, iterations)
            residual = np.linalg.norm(points - centre, axis=1) - radius
            if round_ == 0:
                scale = 1.4826 * np.median(np.abs(residual[keep] - np.median(residual[keep])))
                keep = np.abs(residual) <= max(3.0 * scale, 0.002)
                if keep.sum() < 4:
                    keep = used.copy()
        rms = float(np.sqrt(np.mean(residual[keep] ** 2)))
        if best is None or rms < best[2]:
            best = (centre, keep, rms)
    centre, keep, rms = best
    diff = centre - points[keep]
    jac = diff / np.maximum(np.linalg.norm(diff, axis=1), 1e-12)[:, None]
    dof = max(int(keep.sum()) - 3, 1)
    s2 = float(np.sum((np.linalg.norm(diff, axis=1) - radius) ** 2)) / dof
    try:
        covariance = s2 * np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        covariance = np.full((3, 3), np.inf)
    return centre, covariance, keep, rms


def _gauss_newton_sphere(points, radius, centre, iterations):
    for _ in range(iterations):
        diff = centre - points
        dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
        step, *_ = np.linalg.lstsq(diff / dist[:, None], radius - dist, rcond=None)
        centre = centre + step
        if np.linalg.norm(step) < 1e-9:
            break
    return centre
