"""Triangulate laser scans in full 3D: each station meshed in its own angular domain.

A terrestrial scanner sees the world as a range image: every point is a beam direction
(azimuth, elevation) about the scanner origin plus a range. Neighbouring beams hit
neighbouring surface points unless the beam jumps over a depth discontinuity, so the scan is
triangulated where it is a 2D manifold, in the angular domain, and the triangles are then
used with the 3D points. Structured scans (PTX, E57 grids) are meshed straight from their
row/column grid in O(n) with numpy; unstructured ones by :func:`addon.core.delaunay.triangulate`
on their beam directions (azimuth and elevation about the origin, in the station frame given
by its pose), mapped to the plane by a stereographic projection from the least-seen direction
so that the planar Delaunay triangulation is the spherical one (no seam at +-180 degrees, no
stretching at the zenith). The seed paper's 2.5D XY projection (terrain) and a best-fit plane
are offered for data without a scanner position.

Triangles that the scanner did not actually see as surface are removed:

* *depth discontinuities*: an edge longer than ``max_edge_factor * range * angular_step``
  (range: the nearer end point; angular step: the station's median beam spacing) joins two
  surfaces, one behind the other; with it go edges whose beams are more than
  ``MAX_BEAM_ANGLE_STEPS`` steps apart (angular gaps and the rim of the scanned region);
* *grazing triangles*: the angle between the triangle normal and the beam exceeds
  ``max_incidence_deg``.

Holes therefore stay only where the scanner saw nothing (sky, shadows, lost returns). All
stations go into one triangle list over the scan set's points; colours and intensity follow
through ``birth_vertex`` (``colors[birth_vertex]``). Overlapping stations are not zipped
together: where two stations see the same wall, both layers are kept.

Data form: ``positions`` (n, 3) float64 in the common frame, ``triangles`` (m, 3) int32
oriented so that normals face the scanner (XY: +Z up).

References
----------
G. Turk, M. Levoy, "Zippered polygon meshes from range images" (SIGGRAPH 1994): range-image
triangulation with an edge-length test. B. Curless, M. Levoy (1996): the grazing-angle
rejection of range samples.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .delaunay import triangulate
from .fuse import DROPOUT_HOLE_EDGES
from .scanset import Scan, ScanSet

PROJECTIONS = ("auto", "spherical", "plane", "xy")
#: Edges between beams more than this many angular steps apart are dropped with the edge
#: filter: neighbouring beams are 1 step apart (grid diagonals 1.4); longer edges only appear
#: where a Delaunay triangulation bridges an angular gap or the rim of the scanned region.
MAX_BEAM_ANGLE_STEPS = 4.0


# fuse_scan_set's keywords that mesh_scan_set sets itself, so fusion_options cannot set them twice.
_OWN_FUSION_KEYWORDS = ("denoise", "remove_overlap", "average", "close_holes", "split_creases",
                        "mesh_options", "progress")


def _fusion_keywords(fusion_options: dict | None) -> dict:
    """``fusion_options`` checked against fuse_scan_set's keyword-only parameters."""
    import inspect

    from .fuse import fuse_scan_set

    extra = dict(fusion_options or {})
    accepted = {name for name, p in inspect.signature(fuse_scan_set).parameters.items()
                if p.kind is inspect.Parameter.KEYWORD_ONLY} - set(_OWN_FUSION_KEYWORDS)
    unknown = sorted(set(extra) - accepted)
    if unknown:
        raise ValueError(f"mesh_scan_set: fusion_options {unknown} are not options of fuse_scan_set "
                         f"here; use one of {sorted(accepted)} (the others are mesh_scan_set's own "
                         "keywords)")
    return extra


def mesh_scan_set(scan_set: ScanSet, projection: str = "auto", max_edge_factor: float | None = 8.0,
                  max_incidence_deg: float | None = 85.0, use_grid: bool = True,
                  max_edge_length: float | None = None, progress=None, *, fuse: bool | None = None,
                  denoise: bool = True, remove_overlap: bool = True, average: bool = True,
                  split_creases: bool = True,
                  close_holes: int = DROPOUT_HOLE_EDGES, fusion_options: dict | None = None):
    """Triangulate every station of a scan set and merge them into one mesh.

    Parameters
    ----------
    scan_set : ScanSet
        Not modified. A scan set without stations is treated as one station with an
        identity pose at the origin.
    projection : {"auto", "spherical", "plane", "xy"}
        Domain in which unstructured stations are triangulated. "spherical": the beam
        directions (azimuth, elevation) about the station origin in its local frame (from
        ``Scan.pose``), Delaunay on the sphere of directions;
        "plane": the least-squares plane of the station's points; "xy": the common XY plane
        (terrain, as in the seed paper). "auto" uses the grid for structured stations (when
        ``use_grid``); for the others "xy" when the station origin is far from its points
        (aerial and mapped data), otherwise whichever of "spherical" and "xy" triangulates a
        sample of the points with the shorter edges (:func:`_auto_domain`: a terrestrial
        scanner's points are one surface seen from its origin, terrain is one over XY).
    max_edge_factor : float or None
        Drop triangles with an edge longer than this many times range x angular step
        (grid and spherical only). None or 0 disables.
    max_incidence_deg : float or None
        Drop triangles seen at a larger angle between normal and beam (grid and spherical
        only). None or >= 90 disables.
    use_grid : bool
        Mesh structured stations (``Scan.grid_shape``) from their row/column grid.
    max_edge_length : float or None
        Absolute edge length limit in file units, for every projection. None disables.
    progress : callable(fraction: float, message: str), optional
        Called with 0 < fraction <= 1 as stations are done (:mod:`addon.core.progress`).
    fuse : bool or None
        Make one surface of all stations (:func:`addon.core.fuse.fuse_scan_set`: denoise
        along the beams, drop depth-jump triangles, keep the best station where they
        overlap, close dropout holes). None (default): when the scan set has more than one
        station. False gives each station's own mesh, concatenated, points unchanged.
    denoise, remove_overlap, average : bool
        With ``fuse``: turn off the denoising, the overlap removal, or the averaging of
        overlapping measurements.
    close_holes : int
        With ``fuse``: close holes of at most this many border edges (0 keeps them all;
        default 24, the scanner's dropouts).
    split_creases : bool
        With ``fuse``: split the edges that cut a corner at the crease of their ends' planes
        and leave out triangles off every plane their corners measured
        (:func:`addon.core.fuse.split_crease_edges`); the crease points are new vertices, born
        of the nearer end of their edge. False keeps every vertex an input point.
    fusion_options : dict or None
        With ``fuse``: further keyword options of :func:`addon.core.fuse.fuse_scan_set`
        (for example ``zipper`` or ``one_sided_borders``); None keeps its defaults. A key it
        does not take, or one given here twice, raises ValueError.

    Returns
    -------
    positions : (n', 3) float64
        The vertices used by the triangles, in the common frame.
    triangles : (m, 3) int32
        Indices into ``positions``; normals face the scanner (or +Z for "xy").
    birth_vertex : (n',) int32
        Index in ``scan_set.positions`` of each output vertex.

    Raises
    ------
    ValueError
        Unknown projection, bad positions, or when no station gives a single triangle
        (the message says why for each station).
    """
    if projection not in PROJECTIONS:
        raise ValueError(f"mesh_scan_set: unknown projection {projection!r}; use one of {PROJECTIONS}")
    positions = check_scan_positions(scan_set)
    if fuse is None:
        fuse = len(scan_set.scans) > 1
    if fuse:
        from .fuse import fuse_scan_set

        extra = _fusion_keywords(fusion_options)
        options = {"projection": projection, "max_edge_factor": max_edge_factor,
                   "max_incidence_deg": max_incidence_deg, "use_grid": use_grid,
                   "max_edge_length": max_edge_length}
        positions, triangles, birth, _ = fuse_scan_set(
            scan_set, denoise=denoise, remove_overlap=remove_overlap, average=average,
            close_holes=close_holes, split_creases=split_creases, mesh_options=options,
            progress=progress, **extra)
        return positions, triangles, birth
    scans = scan_set.scans or [Scan("points", np.eye(4), np.zeros(3), 0, len(positions))]
    total = max(1, sum(s.n_points for s in scans))
    parts, problems = [], []
    done = 0
    for scan in scans:
        try:
            local = mesh_station(positions[scan.start:scan.stop], scan, projection, max_edge_factor,
                                 max_incidence_deg, use_grid, max_edge_length)
        except ValueError as exc:
            problems.append(f"station {scan.name!r}: {exc}")
            local = np.zeros((0, 3), np.int64)
        else:
            if len(local) == 0:
                problems.append(f"station {scan.name!r}: every triangle was filtered out")
        parts.append(local + scan.start)
        done += scan.n_points
        if progress is not None:
            progress(done / total, f"station {scan.name} meshed")
    triangles = np.concatenate(parts) if parts else np.zeros((0, 3), np.int64)
    if len(triangles) == 0:
        where = scan_set.source or "scan"
        raise ValueError(f"{where}: no triangles: " + "; ".join(problems))
    # keep the used points, in input order (O(n), no sort)
    used_mask = np.zeros(len(positions), bool)
    used_mask[triangles.ravel()] = True
    used = np.flatnonzero(used_mask).astype(np.int32)
    new_index = np.cumsum(used_mask, dtype=np.int64).astype(np.int32) - 1
    return positions[used], new_index[triangles], used


def check_scan_positions(scan_set: ScanSet) -> np.ndarray:
    """The scan set's positions as (n, 3) float64, or ValueError naming the first bad point."""
    positions = np.asarray(scan_set.positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"{scan_set.source or 'scan'}: positions must be (n, 3), got {positions.shape}")
    if not np.isfinite(positions).all():
        bad = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
        raise ValueError(f"{scan_set.source or 'scan'}: NaN or infinite coordinates (first at point {bad})")
    return positions


def mesh_station(points: np.ndarray, scan: Scan, projection: str = "auto",
                 max_edge_factor: float | None = 8.0, max_incidence_deg: float | None = 85.0,
                 use_grid: bool = True, max_edge_length: float | None = None) -> np.ndarray:
    """Triangles of one station, as (m, 3) int64 indices into ``points`` (its (k, 3) slice).

    See :func:`mesh_scan_set` for the options. Raises ValueError when the station cannot be
    triangulated (fewer than 3 points, all collinear in the chosen domain).
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3:
        raise ValueError(f"{len(points)} points, need at least 3")
    origin = np.asarray(scan.origin, dtype=np.float64)
    rotation = np.asarray(scan.pose, dtype=np.float64)[:3, :3]
    structured = use_grid and scan.grid_shape is not None and scan.grid_index is not None
    method = projection
    if projection == "auto":
        if structured:
            method = "grid"
        else:
            method = _auto_domain(points, origin, rotation)
    elif projection == "spherical" and structured:
        method = "grid"

    if method == "grid":
        triangles = grid_triangles(scan.grid_shape, scan.grid_index, points, origin, rotation)
    elif method == "spherical":
        beams = points - origin
        ranges = np.sqrt(np.einsum("ij,ij->i", beams, beams))
        triangles = _spherical_triangles(beams @ rotation, ranges)
    elif method == "plane":
        triangles = _plane_triangles(points, origin)
    else:
        triangles = _triangulate_2d(points[:, :2])
    scanner_based = method in ("grid", "spherical")
    return filter_triangles(points, triangles, origin if scanner_based else None,
                            max_edge_factor if scanner_based else None,
                            max_incidence_deg if scanner_based else None, max_edge_length,
                            face_origin=scanner_based)


# --- domains -------------------------------------------------------------------------------------

#: Points of the sample on which "auto" compares the sphere of directions with the XY plane.
DOMAIN_SAMPLE = 20_000
#: An origin farther from the points' box than this many box diagonals is no scanner position
#: (aerial or mapped data in projected coordinates: a LAS tile in UTM has its origin 1000 km away).
FAR_ORIGIN_DIAGONALS = 2.0


def _auto_domain(points: np.ndarray, origin: np.ndarray, rotation: np.ndarray) -> str:
    """"spherical" or "xy" for an unstructured station of (k, 3) ``points``.

    Whether the station's origin is where the scanner stood cannot be read from the file (PTS,
    XYZ and LAS carry no pose; a reader gives the origin 0), and the box test it replaces
    was wrong both ways: a scanner with a limited field of view stands outside its points' box
    (the pump scan: 0.8 m in front of it; meshed in XY it got triangles 1-3.7 m long across
    the room), while terrain in local coordinates can have its origin inside. So unless the
    origin is far from the points, both domains triangulate a sample of the points and the one
    whose triangles are shorter (90th percentile of each triangle's longest edge) wins: the
    domain in which the points are a single-valued surface has neighbours that are neighbours
    in 3D too, while the other folds distant parts together.
    """
    low, high = points.min(axis=0), points.max(axis=0)
    diagonal = float(np.linalg.norm(high - low))
    gap = float(np.linalg.norm(np.maximum(low - origin, 0.0) + np.maximum(origin - high, 0.0)))
    if gap > FAR_ORIGIN_DIAGONALS * diagonal:
        return "xy"
    sample = points[:: max(1, len(points) // DOMAIN_SAMPLE)]
    beams = sample - origin
    ranges = np.sqrt(np.einsum("ij,ij->i", beams, beams))
    lengths = {}
    for domain, triangulate_sample in (
            ("spherical", lambda: _spherical_triangles(beams @ rotation, ranges)),
            ("xy", lambda: _triangulate_2d(sample[:, :2]))):
        try:
            triangles = triangulate_sample()
        except ValueError:                  # degenerate in this domain (a wall seen from above)
            continue
        if len(triangles):
            corners = sample[triangles]
            longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
            lengths[domain] = float(np.percentile(longest, 90))
    if not lengths:
        return "spherical"                  # let the full triangulation give its own error
    return min(lengths, key=lambda d: (lengths[d], d != "spherical"))


def _triangulate_2d(uv: np.ndarray) -> np.ndarray:
    triangles, _ = triangulate(uv)
    return triangles.astype(np.int64)


def _plane_triangles(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    centre = points.mean(axis=0)
    # principal axes of the station's points: the normal is the least-variance direction
    _, _, axes = np.linalg.svd(np.cov((points - centre).T))
    u, v = axes[0], axes[1]
    w = np.cross(u, v)                     # right-handed, so CCW in (u, v) means normal w
    if np.dot(w, origin - centre) < 0:      # look at the plane from the scanner's side
        v = -v
        w = -w
    uv = np.column_stack([(points - centre) @ u, (points - centre) @ v])
    return _triangulate_2d(uv)             # CCW in (u, v) = normal along w = u x v


def _spherical_triangles(local: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Spherical Delaunay triangulation of the beam directions, through a plane.

    The unit beam directions are mapped to the plane by a stereographic projection from the
    direction the scanner saw least of (normally the nadir under the tripod). The projection
    is conformal and maps circles to circles, so the plane's Delaunay triangulation *is* the
    Delaunay triangulation on the sphere of directions: unlike raw (azimuth, elevation) it
    has no seam at +-180 degrees and no stretching at the zenith. Triangles bridging angular
    gaps (the projection's convex hull spans them) are long in 3D and the edge filter drops
    them.
    """
    valid = np.flatnonzero(ranges > 0)      # a point at the origin has no direction
    directions = local[valid] / ranges[valid, None]
    pole = _emptiest_direction(directions)
    e1 = np.cross(pole, [1.0, 0.0, 0.0] if abs(pole[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    denominator = 1.0 - directions @ pole
    ok = denominator > 1e-12                # a beam exactly at the pole cannot be projected
    valid, directions, denominator = valid[ok], directions[ok], denominator[ok]
    uv = np.column_stack([directions @ e1, directions @ e2]) / denominator[:, None]
    return valid[_triangulate_2d(uv)]


def _emptiest_direction(directions: np.ndarray) -> np.ndarray:
    """Of the six local axes and the anti-mean direction, the one farthest from any beam."""
    sample = directions[:: max(1, len(directions) // 2_000_000)]
    candidates = [np.array(c, float) for c in
                  ((0, 0, -1), (0, 0, 1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0))]
    mean = sample.mean(axis=0)
    if np.linalg.norm(mean) > 1e-6:
        candidates.append(-mean / np.linalg.norm(mean))
    nearest = [float((sample @ c).max()) for c in candidates]   # cosine to the closest beam
    return candidates[int(np.argmin(nearest))]


def grid_triangles(grid_shape, grid_index: np.ndarray, points: np.ndarray,
                   origin: np.ndarray | None = None, rotation: np.ndarray | None = None) -> np.ndarray:
    """Triangles straight from a structured scan's row/column grid (vectorised, O(n)).

    Parameters
    ----------
    grid_shape : (rows, columns)
    grid_index : (k,) int
        Cell ``row * columns + column`` of each point (cells without a return are absent).
    points : (k, 3) float64
        The station's points (any frame): used to pick the shorter diagonal of each quad.
    origin, rotation : (3,), (3, 3) float64 or None
        Station origin and local -> common rotation. When given and the columns cover a
        full turn of azimuth, the last column is joined to the first.

    Returns
    -------
    (m, 3) int64
        Indices into ``points``; quads with 4 returns give 2 triangles (split along the
        shorter 3D diagonal), quads with 3 give one. Orientation is not normalised.
    """
    rows, cols = (int(v) for v in grid_shape)
    grid_index = np.asarray(grid_index, dtype=np.int64)
    if len(grid_index) != len(points):
        raise ValueError(f"grid_index has {len(grid_index)} cells for {len(points)} points")
    if len(grid_index) and (grid_index.min() < 0 or grid_index.max() >= rows * cols):
        raise ValueError(f"grid_index outside the {rows} x {cols} grid")
    image = np.full(rows * cols, -1, np.int32)
    image[grid_index] = np.arange(len(grid_index), dtype=np.int32)
    image = image.reshape(rows, cols)
    if origin is not None and rotation is not None and cols > 2 and \
            _columns_wrap(image, points, origin, rotation):
        image = np.hstack([image, image[:, :1]])
    if image.shape[0] < 2 or image.shape[1] < 2:
        return np.zeros((0, 3), np.int64)
    out = []
    # blocks of rows keep the temporaries small on 10^7-point scans
    block = max(1, (1 << 20) // image.shape[1])
    for r0 in range(0, image.shape[0] - 1, block):
        sub = image[r0:r0 + block + 1]
        out.extend(_quad_triangles(sub[:-1, :-1].ravel(), sub[:-1, 1:].ravel(),
                                   sub[1:, :-1].ravel(), sub[1:, 1:].ravel(), points))
    out = [t for t in out if len(t)]
    if not out:
        return np.zeros((0, 3), np.int64)
    return np.concatenate(out).astype(np.int64)


def _quad_triangles(a, b, c, d, points):
    """Triangles of the quads with corners a (row, col), b (row, col+1), c (row+1, col), d.

    ::

        c---d     4 returns, split a-d: (a, b, d) (a, d, c); split b-c: (a, b, c) (b, d, c)
        |   |     3 returns: the triangle of the three present corners
        a---b
    """
    present = (a >= 0).astype(np.int8) + (b >= 0) + (c >= 0) + (d >= 0)
    full = np.flatnonzero(present == 4)
    fa, fb, fc, fd = a[full], b[full], c[full], d[full]
    ad = _sq_dist(points, fa, fd) <= _sq_dist(points, fb, fc)
    first = np.empty((len(full), 3), np.int32)
    first[:, 0] = fa
    first[:, 1] = fb
    first[:, 2] = np.where(ad, fd, fc)
    second = np.empty((len(full), 3), np.int32)
    second[:, 0] = np.where(ad, fa, fb)
    second[:, 1] = fd
    second[:, 2] = fc
    three = np.flatnonzero(present == 3)
    ta, tb, tc, td = a[three], b[three], c[three], d[three]
    tri = np.empty((len(three), 3), np.int32)
    # missing a -> (b, d, c); b -> (a, d, c); c -> (a, b, d); d -> (a, b, c)
    tri[:, 0] = np.where(ta < 0, tb, ta)
    tri[:, 1] = np.where(ta < 0, td, np.where(tb < 0, td, tb))
    tri[:, 2] = np.where(td < 0, tc, np.where(tc < 0, td, tc))
    return first, second, tri


def _columns_wrap(image: np.ndarray, points: np.ndarray, origin: np.ndarray,
                  rotation: np.ndarray) -> bool:
    """Do the columns cover a full turn (the last one next to the first)?"""
    rows, cols = image.shape

    def column_azimuth(j):
        idx = image[:, j][image[:, j] >= 0]
        if len(idx) == 0:
            return None
        v = (points[idx] - origin) @ rotation        # beams in the station frame
        return math.atan2(float(v[:, 1].sum()), float(v[:, 0].sum()))

    first, second, last = column_azimuth(0), column_azimuth(1), column_azimuth(cols - 1)
    if first is None or second is None or last is None:
        return False
    step = abs(math.remainder(second - first, 2 * math.pi))
    gap = abs(math.remainder(first - last, 2 * math.pi))
    return step > 0 and abs(step * cols - 2 * math.pi) < 1.5 * step and gap < 1.5 * step


def _sq_dist(points, i, j):
    diff = points[i] - points[j]
    return np.einsum("ij,ij->i", diff, diff)


# --- filters ---------------------------------------------------------------------------------------

def angular_step(beams: np.ndarray, triangles: np.ndarray, sample: int = 200_000) -> float:
    """The station's beam spacing: median angle between the beams of triangle edges (radians).

    Most edges of a range-image triangulation join neighbouring beams, so the median is the
    angular step even where a few edges span gaps. ``beams`` (k, 3) are origin -> point.
    """
    if len(triangles) == 0:
        return 0.0
    pick = triangles[:: max(1, len(triangles) // sample)]
    i = pick[:, [0, 1, 2]].ravel()
    j = pick[:, [1, 2, 0]].ravel()
    if 2 * len(i) > len(beams):
        # every point is an end of several sampled edges: normalise each beam once (the same
        # values, row by row; normalising 2 x 3 m edge ends took 2.1 of the 300 k fusion's 11 s)
        unit = beams / np.linalg.norm(beams, axis=1, keepdims=True)
        u, v = unit[i], unit[j]
    else:
        u = beams[i] / np.linalg.norm(beams[i], axis=1, keepdims=True)
        v = beams[j] / np.linalg.norm(beams[j], axis=1, keepdims=True)
    chord = np.linalg.norm(u - v, axis=1)
    return float(np.median(2.0 * np.arcsin(np.clip(0.5 * chord, 0.0, 1.0))))


def filter_triangles(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray | None,
                     max_edge_factor: float | None, max_incidence_deg: float | None,
                     max_edge_length: float | None, face_origin: bool = False) -> np.ndarray:
    """Keep the triangles the scanner saw as surface (see the module docstring).

    Parameters
    ----------
    points : (k, 3) float64
    triangles : (m, 3) int
    origin : (3,) float64 or None
        Scanner position; None applies ``max_edge_length`` only.
    max_edge_factor, max_incidence_deg, max_edge_length : float or None
        As in :func:`mesh_scan_set`.
    face_origin : bool
        Also reorder corners so every kept normal points towards ``origin``.

    Returns
    -------
    (m', 3) int64
        The kept rows of ``triangles``, in order (a new array). Degenerate triangles are
        always dropped.
    """
    triangles = np.array(triangles, dtype=np.int64, copy=True).reshape(-1, 3)
    if len(triangles) == 0:
        return triangles
    points = np.ascontiguousarray(points, dtype=np.float64)
    use_edge = origin is not None and max_edge_factor is not None and max_edge_factor > 0
    use_incidence = origin is not None and max_incidence_deg is not None and max_incidence_deg < 90
    limit_factor = chord_limit = 0.0
    if use_edge:
        step = angular_step(points - origin, triangles)
        limit_factor = max_edge_factor * step
        chord_limit = 2.0 * math.sin(min(math.pi, MAX_BEAM_ANGLE_STEPS * step) / 2.0)
    cos_limit = math.cos(math.radians(max_incidence_deg)) if use_incidence else 0.0
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    keep = _filter_kernel(points, o, triangles, use_edge, limit_factor, chord_limit, use_incidence,
                          cos_limit, -1.0 if max_edge_length is None else float(max_edge_length),
                          face_origin and origin is not None)
    return triangles[keep]


@njit(cache=True)
def _filter_kernel(points, origin, triangles, use_edge, limit_factor, chord_limit, use_incidence,
                   cos_limit, max_length, face_origin):
    """One pass over the triangles: the tests of :func:`filter_triangles`, no temporaries.

    Reorders the corners of ``triangles`` in place when ``face_origin``; returns keep (m,) bool.
    """
    m = len(triangles)
    keep = np.empty(m, np.bool_)
    p = np.empty((3, 3))
    u = np.empty((3, 3))
    r = np.empty(3)
    for t in range(m):
        for c in range(3):
            v = triangles[t, c]
            rr = 0.0
            for d in range(3):
                p[c, d] = points[v, d]
                u[c, d] = points[v, d] - origin[d]
                rr += u[c, d] * u[c, d]
            r[c] = math.sqrt(rr)
        ax, ay, az = p[1, 0] - p[0, 0], p[1, 1] - p[0, 1], p[1, 2] - p[0, 2]
        bx, by, bz = p[2, 0] - p[0, 0], p[2, 1] - p[0, 1], p[2, 2] - p[0, 2]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        area2 = nx * nx + ny * ny + nz * nz
        ok = area2 > 0.0
        if ok and (use_edge or max_length >= 0.0):
            for c in range(3):
                c2 = (c + 1) % 3
                length = math.sqrt((p[c2, 0] - p[c, 0]) ** 2 + (p[c2, 1] - p[c, 1]) ** 2
                                   + (p[c2, 2] - p[c, 2]) ** 2)
                if max_length >= 0.0 and length > max_length:
                    ok = False
                if use_edge:
                    if length > limit_factor * min(r[c], r[c2]):
                        ok = False
                    elif r[c] > 0.0 and r[c2] > 0.0:
                        chord = math.sqrt((u[c2, 0] / r[c2] - u[c, 0] / r[c]) ** 2
                                          + (u[c2, 1] / r[c2] - u[c, 1] / r[c]) ** 2
                                          + (u[c2, 2] / r[c2] - u[c, 2] / r[c]) ** 2)
                        if chord > chord_limit:
                            ok = False
        if ok and use_incidence:
            cx = (u[0, 0] + u[1, 0] + u[2, 0]) / 3.0
            cy = (u[0, 1] + u[1, 1] + u[2, 1]) / 3.0
            cz = (u[0, 2] + u[1, 2] + u[2, 2]) / 3.0
            dot = abs(nx * cx + ny * cy + nz * cz)
            if dot < cos_limit * math.sqrt(area2 * (cx * cx + cy * cy + cz * cz)):
                ok = False
        if ok and face_origin and nx * u[0, 0] + ny * u[0, 1] + nz * u[0, 2] > 0.0:
            v = triangles[t, 1]
            triangles[t, 1] = triangles[t, 2]
            triangles[t, 2] = v
        keep[t] = ok
    return keep
