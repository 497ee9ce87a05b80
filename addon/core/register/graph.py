"""The global pose graph over pairwise constraints, and the coarse yaw/plan search for levelled
stations without targets."""

from __future__ import annotations

import math

import numpy as np

from .poses import _exp_pose, _log_pose, _thin, invert_pose, make_pose


# --------------------------------------------------------------------------------------------
# 5. Pose graph


def adjust_pose_graph(poses, edges, fixed: int = 0, iterations: int = 20) -> tuple[list, list]:
    """Gauss-Newton adjustment of station poses over pairwise constraints.

    Parameters
    ----------
    poses : list of (4, 4) float
        Starting pose ``X_k`` of each station (its current frame -> reference frame).
    edges : list of (i, j, T_ij (4, 4), information (6, 6))
        ``T_ij`` maps station j's current frame into station i's (ideally ``X_i T_ij = X_j``);
        the residual ``log(X_i^-1 X_j T_ij^-1)`` is a small motion in station i's frame,
        weighted by the information matrix of that pair's fit.
    fixed : int
        The station that defines the frame (kept as it is).

    Returns
    -------
    poses : list of (4, 4) float64
        Adjusted poses.
    residuals : list of (translation m, rotation deg)
        Each edge's remaining disagreement.
    """
    poses = [np.asarray(p, np.float64).copy() for p in poses]
    free = [k for k in range(len(poses)) if k != fixed]
    slot = {k: s for s, k in enumerate(free)}

    def edge_residual(i, j, t_ij):
        return _log_pose(invert_pose(poses[i]) @ poses[j] @ invert_pose(t_ij))

    for _ in range(iterations):
        size = 6 * len(free)
        h = np.zeros((size, size))
        g = np.zeros(size)
        for i, j, t_ij, info in edges:
            e = edge_residual(i, j, t_ij)
            jacobians = {}
            for k in (i, j):
                if k == fixed:
                    continue
                jac = np.empty((6, 6))
                base = poses[k]
                for d in range(6):
                    xi = np.zeros(6)
                    xi[d] = 1e-7
                    poses[k] = _exp_pose(xi) @ base
                    jac[:, d] = (edge_residual(i, j, t_ij) - e) / 1e-7
                    poses[k] = base
                jacobians[k] = jac
            for k, jk in jacobians.items():
                sk = slice(6 * slot[k], 6 * slot[k] + 6)
                g[sk] += jk.T @ info @ e
                for m, jm in jacobians.items():
                    sm = slice(6 * slot[m], 6 * slot[m] + 6)
                    h[sk, sm] += jk.T @ info @ jm
        if not free:
            break
        h += np.eye(len(h)) * 1e-9 * max(np.trace(h) / len(h), 1e-12)
        delta = -np.linalg.solve(h, g)
        for k in free:
            poses[k] = _exp_pose(delta[6 * slot[k]:6 * slot[k] + 6]) @ poses[k]
        if np.abs(delta).max() < 1e-12:
            break
    residuals = []
    for i, j, t_ij, _ in edges:
        e = edge_residual(i, j, t_ij)
        residuals.append((float(np.linalg.norm(e[3:])), math.degrees(float(np.linalg.norm(e[:3])))))
    return poses, residuals


# --------------------------------------------------------------------------------------------
# 6. Coarse start without targets


def coarse_align(source, target, source_origin, target_origin, *, cell: float = 0.1,
                 yaw_step: float = 2.0, max_points: int = 200_000, n_candidates: int = 4, rng=None):
    """Initial guess for levelled stations: yaw about z and a translation, by plan correlation.

    Terrestrial scanners level themselves (dual-axis compensators), so two stations differ by a
    turn about the vertical and a shift. Both clouds are drawn as plan occupancy images of
    ``cell`` metres (walls and furniture as lines); for every yaw the source image is correlated
    with the target's by FFT, and the best peak gives the plan shift. The height shift is the
    best correlation of the two height histograms.

    Parameters
    ----------
    source, target : (n, 3), (m, 3) float
    source_origin, target_origin : (3,) float
        Scanner positions (the source is turned about its own scanner).
    cell : float
        Plan image pixel, metres.
    yaw_step : float
        Yaw search step, degrees.

    n_candidates : int
        How many of the best yaws (local maxima) to return.

    Returns
    -------
    list of (pose (4, 4) float64, score float)
        Source -> target guesses, best correlation (normalised, 0..1) first.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    source = _thin(np.asarray(source, np.float64), max_points, rng)
    target = _thin(np.asarray(target, np.float64), max_points, rng)
    so = np.asarray(source_origin, np.float64)
    to = np.asarray(target_origin, np.float64)
    local_source = source - so
    local_target = target - to
    extent = max(np.abs(local_source[:, :2]).max(), np.abs(local_target[:, :2]).max()) + 2 * cell
    size = int(2 ** math.ceil(math.log2(2 * extent / cell + 1)))
    size = min(size, 2048)
    cell = max(cell, 2 * extent / (size - 1))
    half = size // 2

    def image(points):
        ij = np.floor(points[:, :2] / cell).astype(np.int64) + half
        inside = ((ij >= 0) & (ij < size)).all(1)
        img = np.zeros((size, size))
        np.add.at(img, (ij[inside, 0], ij[inside, 1]), 1.0)
        img = (img > 0).astype(np.float64)                 # occupancy: density falls with range
        return img - img.mean()

    target_image = image(local_target)
    target_fft = np.fft.rfft2(target_image)
    target_norm = np.sqrt(np.sum(target_image ** 2))
    peaks = []                                               # (score, yaw, di, dj) per yaw
    for yaw in np.arange(0.0, 360.0, yaw_step):
        a = math.radians(yaw)
        r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        img = image(np.c_[local_source[:, :2] @ r.T, local_source[:, 2]])
        corr = np.fft.irfft2(np.fft.rfft2(img).conj() * target_fft, s=(size, size))
        k = int(np.argmax(corr))
        score = corr.flat[k] / max(np.sqrt(np.sum(img ** 2)) * target_norm, 1e-300)
        peaks.append((float(score), float(yaw), *np.unravel_index(k, corr.shape)))
    # The best yaws that are local maxima over the yaw circle: a rectangular room correlates
    # nearly as well turned by 180 degrees, so the caller tries a few with ICP.
    scores = np.array([p[0] for p in peaks])
    local_max = (scores >= np.roll(scores, 1)) & (scores >= np.roll(scores, -1))
    order = [int(k) for k in np.argsort(-scores) if local_max[k]][:n_candidates]
    zs, zt = local_source[:, 2], local_target[:, 2]
    zcell = cell / 2
    lo = min(zs.min(), zt.min()) - 1.0
    n_z = int(math.ceil((max(zs.max(), zt.max()) + 1.0 - lo) / zcell)) + 1
    hs = np.bincount(((zs - lo) / zcell).astype(np.int64), minlength=n_z)[:n_z].astype(np.float64)
    ht = np.bincount(((zt - lo) / zcell).astype(np.int64), minlength=n_z)[:n_z].astype(np.float64)
    # Height: the best correlation of the two height histograms (floors and ceilings line up).
    corr_z = np.correlate(np.log1p(ht), np.log1p(hs), mode="full")
    dz = (int(np.argmax(corr_z)) - (n_z - 1)) * zcell
    candidates = []
    for k in order:
        score, yaw, di, dj = peaks[k]
        di = di - size if di >= half else di
        dj = dj - size if dj >= half else dj
        a = math.radians(yaw)
        rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        shift = np.array([di * cell, dj * cell, dz])
        # p_target = to + shift + Rz (p_source - so)
        candidates.append((make_pose(rz, to + shift - rz @ so), score))
    return candidates
