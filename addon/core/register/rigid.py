"""Weighted closed-form rigid fits (Kabsch / Horn / Umeyama without scale; yaw and shift for
levelled stations) and a collinearity measure."""

from __future__ import annotations

import math

import numpy as np

from .poses import make_pose


# --------------------------------------------------------------------------------------------
# 3. Weighted rigid fit


def _weighted_pairs(source, target, weights, need: int, what: str):
    """The fits' common start: (m, 3) float64 ``source`` and ``target``, the (m,) weights
    normalised to sum 1, and the two weighted centroids (3,)."""
    source = np.asarray(source, np.float64).reshape(-1, 3)
    target = np.asarray(target, np.float64).reshape(-1, 3)
    if len(source) != len(target) or len(source) < need:
        raise ValueError(f"{what} needs at least {need} point pairs, got {len(source)}")
    w = np.ones(len(source)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    total = w.sum()
    if len(w) != len(source) or not np.isfinite(total) or total <= 0 or (w < 0).any():
        raise ValueError(f"{what}: the weights must be finite and >= 0, one a pair, not all zero")
    w = w / total
    return source, target, w, w @ source, w @ target


def fit_rigid(source, target, weights=None) -> np.ndarray:
    """Rigid pose minimising ``sum w_i |R s_i + t - d_i|^2`` (Kabsch / Horn / Umeyama, no scale).

    Parameters
    ----------
    source, target : (m, 3) float, m >= 3 (not all on one line for a unique rotation)
    weights : (m,) float >= 0, optional

    Returns
    -------
    (4, 4) float64
        Pose mapping source points onto target points.
    """
    source, target, w, cs, ct = _weighted_pairs(source, target, weights, 3, "a rigid fit")
    h = (source - cs).T @ ((target - ct) * w[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return make_pose(r, ct - r @ cs)


def line_spread(points) -> float:
    """RMS distance of (m, 3) points from their best-fit line (0 when collinear), metres."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 2:
        return 0.0
    s = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(points)))


def fit_level(source, target, weights=None) -> np.ndarray:
    """Turn about the vertical (z) and translation minimising ``sum w_i |R_z s_i + t - d_i|^2``.

    Two levelled stations (a surveyor's dual-axis compensator keeps each scanner's z vertical)
    differ by a yaw and a shift only, so two targets fix them, as in Cyclone; so does a row of
    targets on one line that is not vertical.

    Parameters
    ----------
    source, target : (m, 3) float, m >= 2, not all on one vertical line
    weights : (m,) float >= 0, optional

    Returns
    -------
    (4, 4) float64
        Pose mapping source points onto target points, its rotation about z only.
    """
    source, target, w, cs, ct = _weighted_pairs(source, target, weights, 2, "a levelled fit")
    s = source[:, :2] - cs[:2]
    d = target[:, :2] - ct[:2]
    # 2D Kabsch in closed form: the yaw maximising sum w (s . R d)
    cross = float(np.sum(w * (s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0])))
    dot = float(np.sum(w * (s[:, 0] * d[:, 0] + s[:, 1] * d[:, 1])))
    if math.hypot(cross, dot) < 1e-12:
        raise ValueError("the targets lie on one vertical line, so the turn about it is unknown")
    yaw = math.atan2(cross, dot)
    c, sn = math.cos(yaw), math.sin(yaw)
    r = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    return make_pose(r, ct - r @ cs)
