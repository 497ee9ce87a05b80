"""Weighted closed-form rigid fit (Kabsch / Horn / Umeyama without scale) and a collinearity measure."""

from __future__ import annotations

import numpy as np

from .poses import make_pose


# --------------------------------------------------------------------------------------------
# 3. Weighted rigid fit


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
    source = np.asarray(source, np.float64).reshape(-1, 3)
    target = np.asarray(target, np.float64).reshape(-1, 3)
    if len(source) != len(target) or len(source) < 3:
        raise ValueError(f"a rigid fit needs at least 3 point pairs, got {len(source)}")
    w = np.ones(len(source)) if weights is None else np.asarray(weights, np.float64).reshape(-1)
    w = w / w.sum()
    cs = w @ source
    ct = w @ target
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
