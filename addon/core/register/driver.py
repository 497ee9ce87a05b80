"""The driver: :func:`register_stations` runs targets, the start, pairwise ICP and the pose graph."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from .. import spatial_grid
from ..scanset import Scan, ScanSet, transform_points
from .graph import adjust_pose_graph, coarse_align
from .icp import icp_point_to_plane
from .matching import match_markers
from .poses import _thin, invert_pose
from .report import PairReport, RegistrationReport, StationReport
from .rigid import fit_level, fit_rigid, line_spread
from .targets import find_markers


METHODS = ("markers+icp", "markers", "icp")


@dataclass
class _Station:
    points: np.ndarray         # (n, 3) current common-frame points
    origin: np.ndarray         # (3,) scanner position in the same frame
    intensity: np.ndarray | None
    sample: np.ndarray = None  # (s, 3) points used as ICP source (a subset of target)
    sample_normals: np.ndarray = None  # (s, 3) their normals
    target: np.ndarray = None  # (t, 3) points used as ICP target
    normals: np.ndarray = None  # (t, 3) their normals
    spacing: float = 0.0
    indices: dict = field(default_factory=dict)

    def index_for(self, distance: float):
        """A point index of the target whose cells suit searches of ``distance`` (cached).

        Cells are the search distance, but no wider than four point spacings: on a dense scan a
        cell as wide as a coarse search would hold thousands of points, and the search kernel
        walks several narrow cells (nearest first) more cheaply. Nor narrower than a quarter of
        the distance: a query with no partner walks every cell within reach, (2 reach + 1)^3 of
        them, and at 32 mm on the bunny's 2.4 mm cells that was 15,625 per query, most of the
        run's time. One index per power of two.
        """
        cell = max(min(distance, max(4.0 * self.spacing, 1e-9)), distance / 4.0)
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
                      min_overlap: float = 0.05, max_angle: float = 45.0, max_icp_points: int = 100_000,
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
        ICP steps at the final distance (a third as many, at least 5, at each coarser one).
    trim : float
        Fraction of ICP correspondences trimmed per step.
    min_overlap : float
        Pairs where fewer of the sampled points find a partner (within each level's distance,
        normals agreeing) are not constraints at that level.
    max_angle : float
        ICP pairs points only where their normals differ by at most this (degrees).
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
    marker_edges, level_pairs, problems = [], [], []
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
        marker_edges, level_pairs, problems = _marker_edges(found, names)
        for edge in marker_edges:
            pairs.append(PairReport(edge[0], edge[1], "markers", matches=[list(m) for m in edge[4]]))
        reach = _connected(_graph_of(len(scans), marker_edges), 0)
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

    if use_icp:
        d_final = _prepare_icp(stations, max_distance, max_icp_points, max_target_points, rng)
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
        # Two shared targets (or a row of them) and levelled stations fix a yaw and a shift, as
        # Cyclone does; the rest start from the coarse search.
        _level_starts(stations, poses, placed, level_pairs if method != "icp" else [], d_start, d_final,
                      names, reports, notes, problems)
        for k in range(1, len(scans)):
            if not placed[k]:
                notes.append(f"station {names[k]}: fewer than 3 usable targets shared with a placed "
                             f"station ({'; '.join(problems) or 'none found'}); start from a coarse "
                             f"search")
                _coarse_start(stations, poses, placed, k, d_start, d_final, names, reports, notes)
                placed[k] = True
        poses, icp_pairs = _refine(stations, poses, names, d_start, d_final, iterations, trim, min_overlap,
                                   max_angle)
        pairs += icp_pairs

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
    """Pairwise target constraints (i, j, T_ij, information, matches, centres_i, centres_j);
    the pairs that share only two targets, or targets on one line, as (i, j, centres_i,
    centres_j) for a levelled start; and texts saying why pairs gave no constraint."""
    edges, level, problems = [], [], []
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
            if len(matches) == 2:
                level.append((i, j, a.centres[matches[:, 0]], b.centres[matches[:, 1]]))
            continue
        pa, pb = a.centres[matches[:, 0]], b.centres[matches[:, 1]]
        spread = line_spread(pa)
        if spread < 2.0 * a.radius:
            level.append((i, j, pa, pb))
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
    return edges, level, problems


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
        radius = max(4.0 * s.spacing * math.sqrt(max(len(s.points) / len(target), 1.0)), d_final)
        s.target = target
        s.normals, _ = spatial_grid.estimate_normals(spatial_grid.build_point_index(target, radius), k=16,
                                                     radius=radius)
        # The ICP source is drawn from the target points, so it has their normals.
        rows = np.arange(len(target))
        if len(target) > max_icp_points:
            rows = np.sort(rng.choice(len(target), max_icp_points, replace=False))
        s.sample, s.sample_normals = target[rows], s.normals[rows]
    return d_final


def _overlap(stations, poses, i, j, distance, max_angle=None):
    """Fraction of station j's ICP sample (at most 20 k of it) with a target point of station i
    within ``distance`` and, with ``max_angle`` (degrees), normals that agree that well."""
    relative = invert_pose(poses[i]) @ poses[j]
    step = max(1, len(stations[j].sample) // 20_000)
    sample = stations[j].sample[::step]
    nearest, _ = spatial_grid.nearest_points(stations[i].index_for(distance),
                                             transform_points(relative, sample), distance)
    found = nearest >= 0
    if max_angle is not None and found.any():
        turned = stations[j].sample_normals[::step][found] @ relative[:3, :3].T
        dot = np.abs(np.einsum("ij,ij->i", turned, stations[i].normals[nearest[found]]))
        found[np.flatnonzero(found)[dot < math.cos(math.radians(max_angle))]] = False
    return float(np.mean(found))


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


def _refine(stations, poses, names, d_start, d_final, iterations, trim, min_overlap, max_angle):
    """Coarse to fine over the whole graph: at each correspondence distance from ``d_start``
    halving down to ``d_final``, every pair that overlaps *at that distance* is registered by
    ICP from the current poses, then one pose-graph adjustment moves all stations.

    Deciding overlap at each level's own distance matters: at a coarse distance two views of
    opposite sides of a thin part (a bunny's ear, a wall seen from both rooms) look like an
    overlap, and as constraints at the final distance they would pull the two sides onto each
    other. As the distance shrinks, such pairs fall below ``min_overlap`` and drop out, and
    correspondences whose normals differ by more than ``max_angle`` never pair. Each edge is
    weighted by its ICP information ``sum w a a^T / sigma^2``, which grows with the number of
    correspondences (the overlap) and with the inverse square of the plane residual.

    Returns the adjusted poses and one :class:`PairReport` per final constraint.
    """
    n = len(stations)
    start = [p.copy() for p in poses]
    distances = [d_start]
    while distances[-1] > d_final * 1.0001:
        distances.append(max(distances[-1] / 2, d_final))
    for distance in distances:
        final = distance == distances[-1]
        edges, results = [], []
        for i, j in itertools.combinations(range(n), 2):
            if _overlap(stations, poses, i, j, distance, max_angle) < min_overlap:
                continue
            source, normals = stations[j].sample, stations[j].sample_normals
            if not final:            # coarser levels only bring the clouds within the next one
                step = max(1, len(source) // 20_000)
                source, normals = source[::step], normals[::step]
            try:
                result = icp_point_to_plane(source, stations[i].index_for(distance), stations[i].normals,
                                            invert_pose(poses[i]) @ poses[j], max_distance=distance,
                                            iterations=iterations if final else max(iterations // 3, 5),
                                            trim=trim, tolerance=1e-6 if final else 1e-5,
                                            source_normals=normals, max_angle=max_angle)
            except ValueError:
                continue
            if result.overlap_after < min_overlap:
                continue
            edges.append((i, j, result.pose, result.information))
            results.append(result)
        reach = _connected(_graph_of(n, edges), 0)
        if len(reach) < n:
            text = []
            for k in sorted(set(range(n)) - reach):
                best = max((_overlap(stations, poses, i, k, distance, max_angle), names[i])
                           for i in range(n) if i != k)
                text.append(f"{names[k]} (best: {best[0]:.1%} of its points within "
                            f"{distance * 1000:.0f} mm of {best[1]})")
            raise ValueError("stations do not overlap the others where their start puts them "
                             f"({', '.join(text)}; needed {min_overlap:.0%}). Poses left unchanged")
        poses, errors = adjust_pose_graph(poses, edges, fixed=0)
    pairs = []
    for (i, j, _, _), result, (mm, deg) in zip(edges, results, errors):
        # "before": the final distance at the start poses
        try:
            before = icp_point_to_plane(stations[j].sample, stations[i].index_for(d_final), stations[i].normals,
                                        invert_pose(start[i]) @ start[j], max_distance=d_final, iterations=1,
                                        trim=trim, source_normals=stations[j].sample_normals,
                                        max_angle=max_angle)
            rms_before, plane_rms_before = before.rms_before, before.plane_rms_before
        except ValueError:   # nothing within the final distance at the start
            rms_before = plane_rms_before = float("inf")
        pairs.append(PairReport(i, j, "icp", rms_before=rms_before, rms_after=result.rms_after,
                                plane_rms_before=plane_rms_before, plane_rms_after=result.plane_rms_after,
                                overlap=result.overlap_after, max_distance=d_final,
                                iterations=result.iterations, converged=result.converged,
                                graph_error=(mm * 1000, deg)))
    return poses, pairs


def _graph_of(n, edges):
    graph = {k: set() for k in range(n)}
    for i, j, *_ in edges:
        graph[i].add(j)
        graph[j].add(i)
    return graph


def _level_starts(stations, poses, placed, level_pairs, d_start, d_final, names, reports, notes, problems):
    """Place stations from two shared targets (or targets on one line) and the level.

    A levelled station differs from another by a yaw and a shift (:func:`fit_level`). Two
    targets can be paired two ways (their distance is the same either way; a height
    difference tells the ways apart only when it is large), so both are tried, each with the
    short ICP of the coarse search, and the one that ends with the largest overlap wins.
    Stations placed this way can place others in turn.
    """
    changed = True
    while changed:
        changed = False
        for k in range(1, len(stations)):
            if placed[k]:
                continue
            guesses = []
            for i, j, pa, pb in level_pairs:
                if k not in (i, j) or not placed[j if k == i else i]:
                    continue
                other, mine, theirs = (j, pa, pb) if k == i else (i, pb, pa)
                if float(np.ptp(theirs[:, :2], axis=0).max()) < 0.5:
                    continue           # targets above one another: the yaw is unknown
                orders = [np.arange(len(mine))]
                if len(mine) == 2:
                    orders.append(np.array([1, 0]))
                for order in orders:
                    try:
                        guesses.append((other, fit_level(mine[order], theirs), len(mine)))
                    except ValueError:
                        continue
            best = _best_start(stations, poses, k, guesses, d_start, d_final)
            if best is None:
                continue
            _, pose_k, i, n_targets, overlap = best
            poses[k] = pose_k
            placed[k] = True
            changed = True
            reports[k].start = "two targets + level"
            notes.append(f"station {names[k]}: start from {n_targets} targets shared with {names[i]} "
                         f"({'on one line' if n_targets > 2 else 'fewer than 3'}) and the stations' "
                         f"level (a yaw and a shift; then {overlap:.0%} overlap)")


def _best_start(stations, poses, k, guesses, d_start, d_final):
    """The best of candidate starts (i, T_ki, score) for station k against placed station i:
    each gets a short ICP from a correspondence distance of half a metre; the largest overlap
    at the end, then the smallest plane RMS, wins. Returns (key, pose_k, i, score, overlap) or
    None when no candidate overlaps."""
    best = None
    for i, guess, score in guesses:
        try:
            result = _icp_schedule(stations[k].sample[::4], stations[i], guess, max(0.5, d_start),
                                   max(d_final, 0.02), 10, 0.1)
        except ValueError:
            continue
        key = (round(result.overlap_after, 2), -result.plane_rms_after)
        if best is None or key > best[0]:
            best = (key, poses[i] @ result.pose, i, score, result.overlap_after)
    return best


def _coarse_start(stations, poses, placed, k, d_start, d_final, names, reports, notes):
    """Place station k by the coarse yaw/plan search against the placed stations.

    Each candidate (a few yaws per placed station) is tried by :func:`_best_start`.
    """
    guesses = []
    for i in range(len(stations)):
        if i == k or not placed[i]:
            continue
        for guess, score in coarse_align(stations[k].points, stations[i].points, stations[k].origin,
                                         stations[i].origin):
            guesses.append((i, guess, score))
    best = _best_start(stations, poses, k, guesses, d_start, d_final)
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
