"""Station registration: marker spheres first, then point-to-plane ICP, then one pose graph.

Works on a :class:`~addon.core.scanset.ScanSet` whose stations arrive in the wrong places (two
PTS files, PTX/E57 stations exported unregistered with identity poses, or poses that are only
roughly right). All arrays are flat: points ``(n, 3) float64``, poses ``(4, 4) float64`` mapping
column vectors (``p_common = pose[:3, :3] @ p_local + pose[:3, 3]``), as in ``scanset``.

The chain, as a surveyor runs it in Cyclone or CloudCompare:

1. **Targets.** :func:`find_markers` finds sphere targets of a known radius in each station from
   their bright returns, groups them, fits each centre by Gauss-Newton on ``|p - c| - r`` with
   the centre on the far side of the cap from the scanner, rejects groups that are not sphere
   shaped, and gives each centre a covariance ``s^2 (J^T J)^-1``.
2. **Correspondence without labels.** :func:`match_markers` pairs two stations' centres by their
   mutual distances (distances survive any rigid motion): candidate pairs are nodes, two are
   compatible when their inter-marker distances agree, and the largest compatible set (a maximum
   clique, Bron & Kerbosch 1973) wins, so a missing or a spurious target only drops out.
3. **Rigid fit.** :func:`fit_rigid` solves weighted least squares in closed form (Horn 1987,
   Kabsch 1976, Umeyama 1991 without scale), with per-target residuals.
4. **Refinement.** :func:`icp_point_to_plane` (Chen & Medioni 1992) on the overlap, with
   trimming of the worst correspondences (Chetverikov et al. 2002) and Tukey biweights on the
   plane residuals, reporting RMS before and after and the pose change.
5. **More than two stations.** Every overlapping pair is registered, then one Gauss-Newton
   adjustment of all poses over the pairwise constraints (a pose graph, Lu & Milios 1997), so
   errors do not pile up along a chain.
6. **No targets.** With fewer than three matched targets, :func:`coarse_align` searches yaw and
   plan translation (terrestrial scanners are levelled by their compensator) by FFT correlation
   of plan occupancy images, then ICP takes over; the report says the start was a search.

Nearest neighbours and normals come from :mod:`addon.core.spatial_grid`; rotations from
:mod:`addon.core.rotation`.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field

import numpy as np

from . import rotation, spatial_grid
from .scanset import Scan, ScanSet, transform_points

METHODS = ("markers+icp", "markers", "icp")


# --------------------------------------------------------------------------------------------
# Small pose helpers


def make_pose(rotation_matrix=None, translation=None) -> np.ndarray:
    """(4, 4) float64 pose from a (3, 3) rotation and a (3,) translation (identity by default)."""
    pose = np.eye(4)
    if rotation_matrix is not None:
        pose[:3, :3] = rotation_matrix
    if translation is not None:
        pose[:3, 3] = translation
    return pose


def invert_pose(pose) -> np.ndarray:
    """Inverse of a rigid (4, 4) pose."""
    pose = np.asarray(pose, np.float64)
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def pose_difference(a, b) -> tuple[float, float]:
    """(translation in metres, rotation in degrees) of ``b @ inverse(a)``: how far b is from a.

    The translation is that of the relative motion, i.e. how far the frame origin moves.
    """
    delta = np.asarray(b, np.float64) @ invert_pose(a)
    return float(np.linalg.norm(delta[:3, 3])), math.degrees(rotation.rotation_angle(delta[:3, :3]))


def _exp_pose(xi) -> np.ndarray:
    """(4, 4) pose of a small motion xi = (rotation vector (3,), translation (3,))."""
    return make_pose(rotation.rotation_vector_to_matrix(xi[:3]), xi[3:])


def _log_pose(pose) -> np.ndarray:
    """(6,) (rotation vector, translation) of a pose; the inverse of :func:`_exp_pose`."""
    return np.concatenate([rotation.matrix_to_rotation_vector(pose[:3, :3]), pose[:3, 3]])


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


# --------------------------------------------------------------------------------------------
# 2. Correspondence from mutual distances


def match_markers(a, b, tolerance, max_nodes: int = 2000) -> np.ndarray:
    """Pair two stations' targets without labels, from their mutual distances.

    Candidate pairs ``(i, p)`` are the nodes of a graph; ``(i, p)`` and ``(j, q)`` are joined when
    ``i != j``, ``p != q`` and ``| |a_i - a_j| - |b_p - b_q| | <= tol`` (a rigid motion keeps every
    distance). The largest clique is the largest set of targets consistent with one rigid
    motion. A missing target is simply absent from it, a spurious one fits no distances. Among
    equally large cliques the one with the smallest rigid-fit residual wins.

    Parameters
    ----------
    a : (ka, 3) float, b : (kb, 3) float
        Target centres of the two stations (each in its own frame).
    tolerance : float or (ka, kb, ka, kb)-broadcastable array
        Allowed difference of distances, metres (a scalar, or per pair of candidates).
    max_nodes : int
        Guard on ``ka * kb``.

    Returns
    -------
    (m, 2) int64
        Rows ``(i, p)``: target ``a[i]`` is ``b[p]``. Empty (0, 2) when fewer than 2 agree.
    """
    a = np.asarray(a, np.float64).reshape(-1, 3)
    b = np.asarray(b, np.float64).reshape(-1, 3)
    ka, kb = len(a), len(b)
    if ka < 2 or kb < 2:
        return np.zeros((0, 2), np.int64)
    if ka * kb > max_nodes:
        raise ValueError(f"too many targets to match ({ka} x {kb}); raise the intensity threshold")
    da = np.linalg.norm(a[:, None] - a[None], axis=2)            # (ka, ka)
    db = np.linalg.norm(b[:, None] - b[None], axis=2)            # (kb, kb)
    # compatible[i, p, j, q]: a_i<->b_p and a_j<->b_q agree on the distance.
    diff = np.abs(da[:, None, :, None] - db[None, :, None, :])
    compatible = diff <= tolerance
    eye_a = np.eye(ka, dtype=bool)[:, None, :, None]
    eye_b = np.eye(kb, dtype=bool)[None, :, None, :]
    compatible &= ~eye_a & ~eye_b
    adjacency = compatible.reshape(ka * kb, ka * kb)
    neighbours = [set(np.flatnonzero(row).tolist()) for row in adjacency]
    cliques = _maximum_cliques(neighbours)
    if not cliques or len(cliques[0]) < 2:
        return np.zeros((0, 2), np.int64)
    best, best_rms = None, np.inf
    for clique in cliques:
        pairs = np.array(sorted((n // kb, n % kb) for n in clique), np.int64)
        if len(pairs) >= 3:
            pose = fit_rigid(b[pairs[:, 1]], a[pairs[:, 0]])
            rms = float(np.sqrt(np.mean(np.sum((transform_points(pose, b[pairs[:, 1]])
                                                - a[pairs[:, 0]]) ** 2, axis=1))))
        else:
            rms = float(diff[pairs[0, 0], pairs[0, 1], pairs[1, 0], pairs[1, 1]])
        if rms < best_rms:
            best, best_rms = pairs, rms
    return best


def _maximum_cliques(neighbours) -> list:
    """All cliques of the largest size (Bron-Kerbosch with pivoting over sets of node ids)."""
    found = []
    best = [0]

    def expand(r, p, x):
        if not p and not x:
            if len(r) > best[0]:
                best[0] = len(r)
                found.clear()
            if len(r) == best[0]:
                found.append(sorted(r))
            return
        if len(r) + len(p) < best[0]:
            return                                       # cannot beat the best clique
        pivot = max(p | x, key=lambda u: len(neighbours[u] & p))
        for v in list(p - neighbours[pivot]):
            expand(r | {v}, p & neighbours[v], x & neighbours[v])
            p = p - {v}
            x = x | {v}

    nodes = {v for v, n in enumerate(neighbours) if n}
    expand(set(), nodes, set())
    return found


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


def _thin(points, max_points, rng):
    if len(points) <= max_points:
        return points
    return points[rng.choice(len(points), max_points, replace=False)]


# --------------------------------------------------------------------------------------------
# 7. Stations


@dataclass
class StationReport:
    """What registration did to one station (poses map the station's local frame to common)."""

    name: str
    pose_before: np.ndarray
    pose_after: np.ndarray
    start: str                 # "reference", "markers", "coarse search", "file pose"
    n_markers: int = 0
    marker_sigmas_mm: list = field(default_factory=list)
    rejected_groups: list = field(default_factory=list)

    @property
    def change(self) -> tuple[float, float]:
        """(metres, degrees) the station moved: translation of its scanner origin, turn."""
        return pose_difference(self.pose_before, self.pose_after)


@dataclass
class PairReport:
    """One constraint between stations ``a`` and ``b`` (indices into the scan set's stations).

    ``kind`` is ``"markers"`` (matched targets) or ``"icp"`` (cloud to cloud). For markers,
    ``matches`` lists (target in a, target in b) and ``marker_errors_mm`` each target's final
    disagreement (dx, dy, dz, |e|) in the common frame; for ICP, the RMS values are point
    distances of the correspondences within ``max_distance`` (metres) before and after, and
    ``overlap`` the fraction of b's sampled points that found a partner.
    """

    a: int
    b: int
    kind: str
    matches: list = field(default_factory=list)
    marker_errors_mm: list = field(default_factory=list)
    rms_before: float = float("nan")
    rms_after: float = float("nan")
    plane_rms_before: float = float("nan")
    plane_rms_after: float = float("nan")
    overlap: float = float("nan")
    max_distance: float = float("nan")
    iterations: int = 0
    converged: bool = False
    graph_error: tuple = (0.0, 0.0)   # (mm, degrees) left after the global adjustment


@dataclass
class RegistrationReport:
    """The residual report of :func:`register_stations` (printable, and JSON for a file)."""

    method: str
    reference: str
    stations: list
    pairs: list
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain JSON-ready dict (poses as nested lists, lengths in metres unless named _mm)."""
        def clean(value):
            if isinstance(value, np.ndarray):
                return value.tolist()
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, (list, tuple)):
                return [clean(v) for v in value]
            if isinstance(value, (np.floating, np.integer)):
                return clean(value.item())
            return value

        names = [s.name for s in self.stations]
        stations = []
        for s in self.stations:
            moved, turned = s.change
            stations.append({"name": s.name, "start": s.start, "pose_before": clean(s.pose_before),
                             "pose_after": clean(s.pose_after), "moved_m": moved, "turned_deg": turned,
                             "n_markers": s.n_markers, "marker_sigmas_mm": clean(s.marker_sigmas_mm),
                             "rejected_groups": list(s.rejected_groups)})
        pairs = []
        for p in self.pairs:
            pairs.append({"a": names[p.a], "b": names[p.b], "kind": p.kind, "matches": clean(p.matches),
                          "marker_errors_mm": clean(p.marker_errors_mm), "rms_before_m": clean(p.rms_before),
                          "rms_after_m": clean(p.rms_after), "plane_rms_before_m": clean(p.plane_rms_before),
                          "plane_rms_after_m": clean(p.plane_rms_after), "overlap": clean(p.overlap),
                          "max_distance_m": clean(p.max_distance), "iterations": p.iterations,
                          "converged": p.converged, "graph_error_mm_deg": clean(p.graph_error)})
        return {"format": "scanreel registration report", "version": 1, "method": self.method,
                "reference": self.reference, "stations": stations, "constraints": pairs,
                "notes": list(self.notes)}

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON text (the Blender layer and render/movie.py write it
        beside the scan, :func:`report_path`, through ``addon.formats.atomic``)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def format(self) -> str:
        """The report as text: one line per station, per constraint and per target."""
        names = [s.name for s in self.stations]
        lines = [f"Registration ({self.method}), reference station {self.reference!r}"]
        for s in self.stations:
            moved, turned = s.change
            sig = ""
            if s.marker_sigmas_mm:
                sig = f", {s.n_markers} targets (sigma {min(s.marker_sigmas_mm):.1f}-" \
                      f"{max(s.marker_sigmas_mm):.1f} mm)"
            lines.append(f"  station {s.name}: start {s.start}, moved {moved:.4f} m, "
                         f"turned {turned:.4f} deg{sig}")
        for p in self.pairs:
            head = f"  {p.kind} {names[p.a]} <- {names[p.b]}:"
            if p.kind == "markers":
                errors = [e[3] for e in p.marker_errors_mm]
                rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else float("nan")
                lines.append(f"{head} {len(p.matches)} targets, RMS {rms:.2f} mm, "
                             f"max {max(errors) if errors else float('nan'):.2f} mm")
                for (ia, ib), e in zip(p.matches, p.marker_errors_mm):
                    lines.append(f"      target {ia}<->{ib}: error ({e[0]:+.2f}, {e[1]:+.2f}, "
                                 f"{e[2]:+.2f}) mm, |e| {e[3]:.2f} mm")
            else:
                lines.append(f"{head} overlap {p.overlap:.0%}, point-to-plane RMS "
                             f"{p.plane_rms_before * 1000:.2f} -> {p.plane_rms_after * 1000:.2f} mm, "
                             f"point RMS {p.rms_before * 1000:.2f} -> {p.rms_after * 1000:.2f} mm "
                             f"within {p.max_distance * 1000:.1f} mm, "
                             f"{p.iterations} iterations{'' if p.converged else ' (not converged)'}, "
                             f"graph error {p.graph_error[0]:.2f} mm {p.graph_error[1]:.4f} deg")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def report_path(source: str) -> str:
    """Where the JSON report of a scan file goes: ``<file>.registration.json`` beside it."""
    return f"{source}.registration.json"


@dataclass
class _Station:
    points: np.ndarray         # (n, 3) current common-frame points
    origin: np.ndarray         # (3,) scanner position in the same frame
    intensity: np.ndarray | None
    sample: np.ndarray = None  # (s, 3) points used as ICP source
    target: np.ndarray = None  # (t, 3) points used as ICP target
    normals: np.ndarray = None  # (t, 3) their normals
    spacing: float = 0.0
    indices: dict = field(default_factory=dict)

    def index_for(self, distance: float):
        """A point index of the target whose cells suit searches of ``distance`` (cached).

        Cells are the search distance, but no wider than four point spacings: on a dense scan a
        cell as wide as a coarse search would hold thousands of points, and the search kernel
        walks several narrow cells (nearest first) more cheaply. One index per power of two.
        """
        cell = min(distance, max(4.0 * self.spacing, 1e-9))
        key = math.ceil(math.log2(cell))
        if key not in self.indices:
            self.indices[key] = spatial_grid.build_point_index(self.target, 2.0 ** key)
        return self.indices[key]


def _surface_spacing(points) -> float:
    """Mean sampling step ``sqrt(A / n)`` of a scanned surface of area ``A``, metres.

    Counts occupied voxels of 1/200 of the cloud's size: a surface of area ``A`` fills about
    ``A / h^2`` of them. Unlike :func:`addon.core.spacing.estimate_spacing` (the median step,
    dominated by the dense near field of a terrestrial scan) this is the area-weighted step,
    what ICP correspondence distances must bridge across a whole station.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 2:
        return 0.0
    size = float(np.ptp(points, axis=0).max())
    h = size / 200.0 or 1.0
    cells = np.floor((points - points.min(0)) / h).astype(np.int64)
    occupied = len(np.unique((cells[:, 0] * 201 + cells[:, 1]) * 201 + cells[:, 2]))
    return float(math.sqrt(occupied * h * h / len(points)))


def register_stations(scan_set: ScanSet, method: str = "markers+icp", *, marker_radius: float = 0.2,
                      intensity_threshold: float = 0.8, max_distance: float | None = None,
                      initial_error: float | None = None, iterations: int = 30, trim: float = 0.1,
                      min_overlap: float = 0.05, max_icp_points: int = 100_000,
                      max_target_points: int = 400_000, seed: int = 0):
    """Register every station of a scan set to the first one.

    Parameters
    ----------
    scan_set : ScanSet
        Two or more stations; their points are taken where their current poses put them. Not
        modified.
    method : {"markers+icp", "markers", "icp"}
        ``"markers"``: sphere targets only (every station must share three targets, not on one
        line, with another). ``"icp"``: clouds only, starting from the current poses, which must
        put overlapping stations within ``initial_error`` of each other. ``"markers+icp"``: targets
        give the start, ICP refines; a station with fewer than three shared targets starts from
        the coarse search, and the report says so.
    marker_radius : float
        Sphere target radius (metres).
    intensity_threshold : float
        Returns brighter than this are target candidates.
    max_distance : float, optional
        Final ICP correspondence distance (default three times the point spacing).
    initial_error : float, optional
        How wrong the start may be (metres); ICP begins at the first halving of this that
        reaches ``max_distance``. Default: from the target residuals, or 16 x ``max_distance``
        when starting from the file poses.
    iterations : int
        ICP steps at the final distance (half as many at each coarser one).
    trim : float
        Fraction of ICP correspondences trimmed per step.
    min_overlap : float
        Pairs where fewer of the sampled points find a partner are not constraints.
    max_icp_points, max_target_points : int
        Random sample sizes of the ICP source and target per station.
    seed : int
        Seeds the samples.

    Returns
    -------
    registered : ScanSet
        A new scan set: points moved, poses and origins updated, normals turned; station 0 as
        it was. ``metadata["registration"]`` holds the report as a dict.
    report : RegistrationReport

    Raises
    ------
    ValueError
        With what was found (targets per station, matches, overlaps) when a station cannot be
        placed; nothing is returned then and ``scan_set`` is unchanged.
    """
    if method not in METHODS:
        raise ValueError(f"registration method must be one of {METHODS}, got {method!r}")
    scan_set.validate()
    scans = scan_set.scans
    if len(scans) < 2:
        raise ValueError(f"{scan_set.source or 'scan set'}: registration needs at least two stations, "
                         f"got {len(scans)}")
    names = [s.name for s in scans]
    rng = np.random.default_rng(seed)
    stations = []
    for scan in scans:
        if scan.n_points < 10:
            raise ValueError(f"station {scan.name!r} has only {scan.n_points} points")
        intensity = None if scan_set.intensity is None else scan_set.intensity[scan.slice]
        stations.append(_Station(scan_set.positions[scan.slice], np.asarray(scan.origin, np.float64),
                                 intensity))
    notes = []
    reports = [StationReport(s.name, np.asarray(s.pose, np.float64).copy(), None, "file pose")
               for s in scans]
    reports[0].start = "reference"
    poses = [np.eye(4) for _ in scans]       # X_k: station k's current frame -> reference frame
    placed = [False] * len(scans)
    placed[0] = True
    pairs: list[PairReport] = []
    marker_edges = []
    use_markers = method in ("markers", "markers+icp")
    use_icp = method in ("icp", "markers+icp")

    if use_markers:
        if scan_set.intensity is None:
            raise ValueError(f"{scan_set.source or 'scan set'}: no intensity values, so no bright "
                             f"targets can be found; use method='icp'")
        found = [find_markers(s.points, s.intensity, marker_radius, viewpoint=s.origin,
                              threshold=intensity_threshold) for s in stations]
        for k, markers in enumerate(found):
            reports[k].n_markers = len(markers)
            reports[k].marker_sigmas_mm = [round(float(v) * 1000, 3) for v in markers.sigmas]
            reports[k].rejected_groups = list(markers.rejected)
        marker_edges, problems = _marker_edges(found, names)
        for edge in marker_edges:
            pairs.append(PairReport(edge[0], edge[1], "markers", matches=[list(m) for m in edge[4]]))
        graph = {k: set() for k in range(len(scans))}
        for i, j, *_ in marker_edges:
            graph[i].add(j)
            graph[j].add(i)
        reach = _connected(graph, 0)
        if method == "markers" and len(reach) < len(scans):
            missing = [names[k] for k in range(len(scans)) if k not in reach]
            found_text = "; ".join(f"{names[k]}: {len(m)} targets" for k, m in enumerate(found))
            raise ValueError(f"cannot place station(s) {', '.join(missing)} from targets of radius "
                             f"{marker_radius} m ({found_text}); " + "; ".join(problems)
                             + ". Poses left unchanged")
        if marker_edges:
            start = _spanning_poses(len(scans), marker_edges, reach)
            sub = [e[:4] for e in marker_edges if e[0] in reach and e[1] in reach]
            start, _ = adjust_pose_graph(start, sub, fixed=0)
            for k in reach:
                poses[k] = start[k]
                placed[k] = True
                if k:
                    reports[k].start = "markers"
        for k in range(len(scans)):
            if not placed[k]:
                notes.append(f"station {names[k]}: fewer than 3 usable targets shared with a placed "
                             f"station ({'; '.join(problems) or 'none found'}); start from a coarse "
                             f"search")

    if use_icp:
        d_final = _prepare_icp(stations, max_distance, max_icp_points, max_target_points, rng)
        icp_edges = []
        if method == "icp":
            if initial_error is None:
                initial_error = 16 * d_final
            for k in range(1, len(scans)):
                placed[k] = True
        else:
            marker_rms = [e[3] for edge in marker_edges for e in _marker_errors(edge, poses)]
            if initial_error is None:
                initial_error = max(4 * (max(marker_rms) if marker_rms else 0.0), 4 * d_final)
        d_start = d_final * 2 ** max(0, math.ceil(math.log2(max(initial_error / d_final, 1.0))))
        # Stations with no start from targets: the coarse search ("icp" trusts the file poses,
        # as CloudCompare's ICP expects a rough alignment; where they overlap nothing, the
        # check after the pairs below says so).
        for k in range(1, len(scans)):
            if not placed[k]:
                _coarse_start(stations, poses, placed, k, d_start, d_final, names, reports, notes)
                placed[k] = True
        # Every overlapping pair
        for i, j in itertools.combinations(range(len(scans)), 2):
            overlap = _overlap(stations, poses, i, j, d_start)
            if overlap < min_overlap:
                continue
            init = invert_pose(poses[i]) @ poses[j]
            result = _icp_schedule(stations[j].sample, stations[i], init, d_start, d_final,
                                   iterations, trim)
            if result.overlap_after < min_overlap:
                continue
            icp_edges.append((i, j, result.pose, result.information))
            pairs.append(PairReport(i, j, "icp", rms_before=result.rms_before, rms_after=result.rms_after,
                                    plane_rms_before=result.plane_rms_before,
                                    plane_rms_after=result.plane_rms_after,
                                    overlap=result.overlap_after, max_distance=d_final,
                                    iterations=result.iterations, converged=result.converged))
        graph = {k: set() for k in range(len(scans))}
        for i, j, *_ in icp_edges:
            graph[i].add(j)
            graph[j].add(i)
        reach = _connected(graph, 0)
        if len(reach) < len(scans):
            lonely = [k for k in range(len(scans)) if k not in reach]
            text = []
            for k in lonely:
                best = max(((_overlap(stations, poses, i, k, d_start), names[i]) for i in range(len(scans))
                            if i != k))
                text.append(f"{names[k]} (best: {best[0]:.1%} of its points within "
                            f"{d_start * 1000:.0f} mm of {best[1]})")
            raise ValueError("stations do not overlap the others where their start puts them "
                             f"({', '.join(text)}; needed {min_overlap:.0%}). Poses left unchanged")
        poses, errors = adjust_pose_graph(poses, icp_edges, fixed=0)
        icp_pairs = [p for p in pairs if p.kind == "icp"]
        for p, (mm, deg) in zip(icp_pairs, errors):
            p.graph_error = (mm * 1000, deg)

    # Final per-target residuals in the reference frame
    marker_pairs = [p for p in pairs if p.kind == "markers"]
    for p, edge in zip(marker_pairs, marker_edges):
        p.marker_errors_mm = [list(e) for e in _marker_errors(edge, poses, 1000.0)]
    registered = _apply(scan_set, poses)
    for k, report in enumerate(reports):
        report.pose_after = registered.scans[k].pose.copy()
    report = RegistrationReport(method, names[0], reports, pairs, notes)
    registered.metadata["registration"] = report.to_dict()
    return registered, report


def _marker_edges(found, names):
    """Pairwise target constraints (i, j, T_ij, information, matches, centres_i, centres_j), and
    texts saying why other pairs gave none."""
    edges, problems = [], []
    for i, j in itertools.combinations(range(len(found)), 2):
        a, b = found[i], found[j]
        if len(a) == 0 or len(b) == 0:
            empty = [names[k] for k, m in ((i, a), (j, b)) if len(m) == 0]
            problems.append(f"no targets found in {', '.join(empty)}")
            continue
        sig = np.sqrt(a.sigmas[:, None] ** 2 + b.sigmas[None, :] ** 2)          # (ka, kb)
        # Distances between two pairs of fitted centres differ by at most ~4 sigma of the four
        # centres, plus 1 % of the radius for a faceted or dented target.
        tol = 4.0 * np.sqrt(sig[:, :, None, None] ** 2 + sig[None, None, :, :] ** 2) + 0.01 * a.radius
        matches = match_markers(a.centres, b.centres, np.minimum(tol, 0.25 * a.radius + 0.0))
        if len(matches) < 3:
            problems.append(f"{names[i]} ({len(a)} targets) and {names[j]} ({len(b)}) share "
                            f"{len(matches)} matching target(s), need 3")
            continue
        pa, pb = a.centres[matches[:, 0]], b.centres[matches[:, 1]]
        spread = line_spread(pa)
        if spread < 2.0 * a.radius:
            problems.append(f"the {len(matches)} targets shared by {names[i]} and {names[j]} lie on one "
                            f"line (only {spread * 1000:.0f} mm off it), so the turn about it is unknown")
            continue
        cov = a.covariances[matches[:, 0]] + b.covariances[matches[:, 1]]
        weights = 1.0 / np.maximum(np.trace(cov, axis1=1, axis2=2), 1e-12)
        t_ij = fit_rigid(pb, pa, weights)
        r = t_ij[:3, :3]
        info = np.zeros((6, 6))
        moved = transform_points(t_ij, pb)
        for k in range(len(matches)):
            c = a.covariances[matches[k, 0]] + r @ b.covariances[matches[k, 1]] @ r.T
            w = np.linalg.inv(c + np.eye(3) * 1e-12)
            x = moved[k]
            jac = np.hstack([-np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]]), np.eye(3)])
            info += jac.T @ w @ jac
        edges.append((i, j, t_ij, info, [tuple(int(v) for v in m) for m in matches], pa, pb))
    return edges, problems


def _marker_errors(edge, poses, scale=1.0):
    """(dx, dy, dz, |e|) per matched target of a marker edge at the given poses (reference frame)."""
    i, j, _, _, _, pa, pb = edge
    errors = (transform_points(poses[j], pb) - transform_points(poses[i], pa)) * scale
    return [(float(e[0]), float(e[1]), float(e[2]), float(np.linalg.norm(e))) for e in errors]


def _connected(graph, start):
    seen, todo = {start}, [start]
    while todo:
        k = todo.pop()
        for m in graph[k]:
            if m not in seen:
                seen.add(m)
                todo.append(m)
    return seen


def _spanning_poses(n, edges, reach):
    """Poses of the reachable stations by walking edges out from station 0."""
    poses = [np.eye(4) for _ in range(n)]
    done = {0}
    changed = True
    while changed:
        changed = False
        for i, j, t_ij, *_ in edges:
            if i in done and j not in done:
                poses[j] = poses[i] @ t_ij
                done.add(j)
                changed = True
            elif j in done and i not in done:
                poses[i] = poses[j] @ invert_pose(t_ij)
                done.add(i)
                changed = True
    return poses


def _prepare_icp(stations, max_distance, max_icp_points, max_target_points, rng):
    """Samples, indices and normals per station; returns the final correspondence distance."""
    spacings = []
    for s in stations:
        s.spacing = _surface_spacing(s.points)
        spacings.append(s.spacing)
    d_final = float(max_distance) if max_distance else 3.0 * float(np.median(spacings))
    if not d_final > 0:
        raise ValueError("cannot choose an ICP distance: the stations' points coincide")
    for s in stations:
        target = _thin(s.points, max_target_points, rng)
        s.sample = _thin(s.points, max_icp_points, rng)
        radius = max(4.0 * s.spacing * math.sqrt(max(len(s.points) / len(target), 1.0)), d_final)
        s.target = target
        s.normals, _ = spatial_grid.estimate_normals(spatial_grid.build_point_index(target, radius), k=16,
                                                     radius=radius)
    return d_final


def _overlap(stations, poses, i, j, distance):
    """Fraction of station j's ICP sample within ``distance`` of station i's target points."""
    relative = invert_pose(poses[i]) @ poses[j]
    sample = stations[j].sample[:: max(1, len(stations[j].sample) // 20_000)]
    nearest, _ = spatial_grid.nearest_points(stations[i].index_for(distance),
                                             transform_points(relative, sample), distance)
    return float(np.mean(nearest >= 0))


def _icp_schedule(source, target, init, d_start, d_final, iterations, trim):
    """ICP at halving correspondence distances from d_start down to d_final.

    The coarser stages only need to bring the clouds within the next distance: they use at
    most 20 k source points, a third of the steps and a looser stop (1e-5 of the cloud's size);
    the final stage uses every sampled point.
    """
    pose = init
    distance = d_start
    coarse = source[:: max(1, len(source) // 20_000)]
    while True:
        final = distance <= d_final * 1.0001
        result = icp_point_to_plane(source if final else coarse, target.index_for(distance), target.normals,
                                    pose, max_distance=distance,
                                    iterations=iterations if final else max(iterations // 3, 5), trim=trim,
                                    tolerance=1e-6 if final else 1e-5)
        pose = result.pose
        if final:
            break
        distance = max(distance / 2, d_final)
    if d_start != d_final:   # "before" at the final distance, from the start pose
        try:
            before = icp_point_to_plane(source, target.index_for(d_final), target.normals, init,
                                        max_distance=d_final, iterations=1, trim=trim)
            result.rms_before, result.plane_rms_before = before.rms_before, before.plane_rms_before
        except ValueError:   # nothing within the final distance at the start
            result.rms_before = result.plane_rms_before = float("inf")
    return result


def _coarse_start(stations, poses, placed, k, d_start, d_final, names, reports, notes):
    """Place station k by the coarse yaw/plan search against the placed stations.

    Each candidate (a few yaws per placed station) is tried with a short ICP from a
    correspondence distance of half a metre; the one that ends with the largest overlap at the
    final distance, then the smallest plane RMS, wins.
    """
    best = None
    for i in range(len(stations)):
        if i == k or not placed[i]:
            continue
        candidates = coarse_align(stations[k].points, stations[i].points, stations[k].origin,
                                  stations[i].origin)
        for guess, score in candidates:
            try:
                result = _icp_schedule(stations[k].sample[::4], stations[i], guess, max(0.5, d_start),
                                       max(d_final, 0.02), 10, 0.1)
            except ValueError:
                continue
            key = (round(result.overlap_after, 2), -result.plane_rms_after)
            if best is None or key > best[0]:
                best = (key, poses[i] @ result.pose, i, score, result.overlap_after)
    if best is None:
        raise ValueError(f"station {names[k]}: the coarse search found no placement that overlaps "
                         f"another station. Poses left unchanged")
    _, pose_k, i, score, overlap = best
    poses[k] = pose_k
    reports[k].start = "coarse search"
    notes.append(f"station {names[k]}: start from a coarse yaw/plan search against {names[i]} "
                 f"(correlation {score:.2f}, then {overlap:.0%} overlap), not from targets")


def _apply(scan_set, poses):
    """A new scan set with station k's points moved by poses[k] and its pose updated."""
    positions = scan_set.positions.copy()
    normals = None if scan_set.normals is None else scan_set.normals.copy()
    scans = []
    for scan, delta in zip(scan_set.scans, poses):
        positions[scan.slice] = transform_points(delta, scan_set.positions[scan.slice])
        if normals is not None:
            normals[scan.slice] = (scan_set.normals[scan.slice].astype(np.float64) @ delta[:3, :3].T
                                   ).astype(scan_set.normals.dtype)
        scans.append(Scan(scan.name, delta @ np.asarray(scan.pose, np.float64),
                          transform_points(delta, np.asarray(scan.origin, np.float64)[None])[0],
                          scan.start, scan.stop, scan.grid_shape, scan.grid_index))
    return ScanSet(positions, scan_set.colors, scan_set.intensity, normals, scans, scan_set.source,
                   dict(scan_set.metadata))
