"""One surface from many stations: denoise, mesh, keep the best measurement per region, fill dropouts.

Every station is first denoised along its beams (:mod:`addon.core.denoise`: a robust local
plane per point, which also gives a normal, a plane and the station's noise at every range) and
meshed in its own range image (:mod:`addon.core.scanmesh`). Triangles that bridge a depth jump
are dropped: an edge whose end points each lie off the other's fitted plane by more than the
noise allows, and which runs along the beam, joins a surface to one behind it.

Unstructured stations (no range image) are denoised the same way through their k nearest
points (:func:`addon.core.denoise.neighbour_lists`, :func:`addon.core.denoise.denoise_points`)
when their scanner position is known.

Where stations overlap, each point is projected into every other structured station's range
image (its angular grid is fitted from the points: :func:`fit_angular_grid`), as Turk and Levoy
(1994) and Curless and Levoy (1996) look range images up; a station without an angular grid
(an unstructured one, or a range image that is not a panorama such as the Stanford bunny's
Cyberware scans) is looked up through its nearest sample instead (:func:`_cover_nearest`). Another station *covers* the point
when the pixel it falls on holds a fitted plane with the same orientation that passes within
three combined noise sigmas of it. Each covered point is then owned by the station with the
better measurement there, the larger ``cos(incidence) / range^2`` (Turk and Levoy's confidence
``cos`` times the sample density, which falls with range squared). Kept points also move along
their own beam towards the other station's plane, by the other's share of the two confidences
(a weighted average of the redundant measurements, as VRIP averages distances). A triangle
stays with its station when at least two of its corners are owned there, so the stations meet
at the border of their regions with neither a second layer nor a gap wider than a triangle;
the small holes left there and the scanner's dropouts are closed by ear clipping
(:func:`addon.core.holes.close_small_holes`), while big holes (where nothing was seen) stay open.

Data form: positions (n, 3) float64 in the common frame, triangles (m, 3) int32 facing the
scanner, ``birth_vertex`` (n,) int32 into the scan set's points (colours and intensity follow
through it: the output vertices are the input points moved along their beams, and the crease
points where an edge cut a corner (:func:`split_crease_edges`), born of the nearer end).

References
----------
G. Turk, M. Levoy, "Zippered polygon meshes from range images" (SIGGRAPH 1994). B. Curless,
M. Levoy, "A volumetric method for building complex models from range images" (SIGGRAPH 1996).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from . import denoise as dn
from .scanner import _trace
from .scanset import Scan, ScanSet

#: Dropout holes up to this many border edges are closed by default (a lost return leaves a
#: hole of 4-8 edges in a grid mesh; a few neighbouring lost returns up to about 24).
DROPOUT_HOLE_EDGES = 24
#: Another station covers a point when its plane passes within this many combined sigmas.
COVER_SIGMAS = 3.0
#: ... and its normal is within this angle of the point's (degrees).
COVER_NORMAL_DEG = 60.0
#: Depth-jump test: an edge is a jump when each end is off the other's plane by more than this
#: many noise sigmas plus JUMP_EDGE_SLACK of the edge length, and the edge is within
#: JUMP_BEAM_DEG of the beam (a corner's edges cross the beam; a jump's run along it).
JUMP_SIGMAS = 4.0
JUMP_EDGE_SLACK = 0.2
JUMP_BEAM_DEG = 45.0
#: Where an edge end has no fitted plane, a climb in range of more than this many beam
#: footprints (range x angular step; a plane seen at 72 degrees climbs 3) counts as a jump.
JUMP_UNFITTED_FOOTPRINTS = 3.0
#: Unstructured stations are denoised through this many nearest points (the point included):
#: 16 left 10 % of the normals on the test room more than 11 degrees off, 32 within 3.
UNSTRUCTURED_NEIGHBOURS = 32
#: A station without an angular grid covers a point when its nearest sample is this many of its
#: median point spacings away at most.
COVER_SPACINGS = 1.5
#: Half-width (pixels) of the box mean that smooths the confidences before the owners are chosen.
OWNER_SMOOTHING = 3
#: Confidence of a point without a fitted plane, as cos(incidence): below any real plane's.
UNFITTED_CONFIDENCE = 1e-3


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


@dataclass
class FusionReport:
    """What the fusion did, per station and overall (counts of points or triangles)."""

    stations: list = field(default_factory=list)
    n_denoised: int = 0
    n_jump_triangles: int = 0
    n_redundant_points: int = 0
    n_redundant_triangles: int = 0
    n_averaged: int = 0
    n_holes_closed: int = 0
    n_crease_points: int = 0
    n_unsupported_triangles: int = 0
    n_reselected_planes: int = 0
    notes: list = field(default_factory=list)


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


def confidence(points: np.ndarray, normals: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(k,) float64 ``cos(incidence) / range^2`` of each measurement (0 where no normal)."""
    beams = np.asarray(points, np.float64) - np.asarray(origin, np.float64)
    r2 = np.einsum("ij,ij->i", beams, beams)
    cos = np.abs(np.einsum("ij,ij->i", beams, normals)) / np.sqrt(np.maximum(r2, 1e-300))
    return np.where(r2 > 0, cos / np.maximum(r2, 1e-300), 0.0)


@njit(cache=True, parallel=True)
def _cover_kernel(points, normals, sigma, weight, origin, rotation, a0, step_az, e0, step_el, wrap,
                  image, b_points, b_normals, b_offsets, b_sigma, b_weight, b_fitted, cover_sigmas,
                  cos_normal, out_weight, out_distance):
    """For every query point the best covering measurement of station B (see the module).

    ``out_weight`` (q,): B's confidence there (0: not covered); ``out_distance`` (q,): signed
    distance of the query to B's plane (positive towards B's scanner).
    """
    rows, cols = image.shape
    for q in prange(len(points)):
        out_weight[q] = 0.0
        out_distance[q] = 0.0
        if weight[q] <= 0.0:
            continue
        has_normal = (normals[q, 0] != 0.0) or (normals[q, 1] != 0.0) or (normals[q, 2] != 0.0)
        dx = points[q, 0] - origin[0]
        dy = points[q, 1] - origin[1]
        dz = points[q, 2] - origin[2]
        lx = rotation[0, 0] * dx + rotation[1, 0] * dy + rotation[2, 0] * dz
        ly = rotation[0, 1] * dx + rotation[1, 1] * dy + rotation[2, 1] * dz
        lz = rotation[0, 2] * dx + rotation[1, 2] * dy + rotation[2, 2] * dz
        az = math.atan2(ly, lx)
        el = math.atan2(lz, math.sqrt(lx * lx + ly * ly))
        rc = (el - e0) / step_el
        turn = 2.0 * math.pi / abs(step_az)
        cc = (az - a0) / step_az
        cc = cc - turn * math.floor(cc / turn)       # into [0, turn)
        r0 = int(math.floor(rc + 0.5))
        c0 = int(math.floor(cc + 0.5))
        best = 0.0
        best_d = 0.0
        for dr in range(-1, 2):
            rr = r0 + dr
            if rr < 0 or rr >= rows:
                continue
            for dc in range(-1, 2):
                c = c0 + dc
                if c < 0 or c >= cols:
                    if not wrap:
                        continue
                    c = c % cols
                j = image[rr, c]
                if j < 0 or b_weight[j] <= 0.0 or not b_fitted[j]:
                    continue              # only a fitted plane can cover a point
                if has_normal:
                    cosn = (normals[q, 0] * b_normals[j, 0] + normals[q, 1] * b_normals[j, 1]
                            + normals[q, 2] * b_normals[j, 2])
                    if cosn < cos_normal:
                        continue
                d = (b_normals[j, 0] * points[q, 0] + b_normals[j, 1] * points[q, 1]
                     + b_normals[j, 2] * points[q, 2] - b_offsets[j])
                tol = cover_sigmas * math.sqrt(sigma[q] * sigma[q] + b_sigma[j] * b_sigma[j])
                if abs(d) > tol:
                    continue
                if b_weight[j] > best:
                    best = b_weight[j]
                    best_d = d
        out_weight[q] = best
        out_distance[q] = best_d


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


def _cover_nearest(pa, na, noise_a, wa, index_b, radius, reach_b, pb, nb, ob, noise_b, wb, fitted_b,
                   cover_sigmas, cos_normal):
    """As :func:`_cover_kernel` for a station B without an angular grid: B's nearest point.

    B covers a point of A when B's nearest measurement lies within ``reach_b`` (B's own point
    spacing there, times :data:`COVER_SPACINGS`, so B has a sample there; searched up to
    ``radius``) and has a fitted plane of the same orientation
    passing within ``cover_sigmas`` combined noise sigmas. Returns (B's confidence there, 0
    where not covered; the signed distance to B's plane, positive on the side A's normal
    points to).
    """
    from .spatial_grid import nearest_points

    out_w = np.zeros(len(pa))
    out_d = np.zeros(len(pa))
    j, dist = nearest_points(index_b, pa, radius)
    q = np.flatnonzero((j >= 0) & (wa > 0))
    j = j[q]
    ok = fitted_b[j] & (wb[j] > 0) & (dist[q] <= reach_b[j])
    na_q = na[q]
    has_normal = np.abs(na_q).sum(axis=1) > 0
    # without an angular grid a station's origin is what its file says (a range image's frame
    # origin, not always a scanner position), so its normals may face the other way: the
    # orientations are compared up to sign and B's distance is returned along A's normal
    cos = np.einsum("ij,ij->i", na_q, nb[j])
    ok &= ~has_normal | (np.abs(cos) >= cos_normal)
    d = (np.einsum("ij,ij->i", nb[j], pa[q]) - ob[j]) * np.where(cos < 0, -1.0, 1.0)
    ok &= np.abs(d) <= cover_sigmas * np.sqrt(noise_a[q] ** 2 + noise_b[j] ** 2)
    out_w[q[ok]] = wb[j[ok]]
    out_d[q[ok]] = d[ok]
    return out_w, out_d


@njit(cache=True, parallel=True)
def _jump_kernel(points, triangles, normals, offsets, noise, fitted, origin, sigmas, slack, cos_beam,
                 step, long_jump):
    """keep (m,) bool: False where a triangle edge jumps in depth (see the module)."""
    m = len(triangles)
    keep = np.ones(m, np.bool_)
    for t in prange(m):
        for c in range(3):
            v = triangles[t, c]
            w = triangles[t, (c + 1) % 3]
            ex = points[w, 0] - points[v, 0]
            ey = points[w, 1] - points[v, 1]
            ez = points[w, 2] - points[v, 2]
            length = math.sqrt(ex * ex + ey * ey + ez * ez)
            if length <= 0.0:
                continue
            bx = 0.5 * (points[w, 0] + points[v, 0]) - origin[0]
            by = 0.5 * (points[w, 1] + points[v, 1]) - origin[1]
            bz = 0.5 * (points[w, 2] + points[v, 2]) - origin[2]
            bn = math.sqrt(bx * bx + by * by + bz * bz)
            if bn <= 0.0 or abs(ex * bx + ey * by + ez * bz) < cos_beam * length * bn:
                continue
            # an end without a fitted plane (clutter, dropouts around it) cannot vouch for
            # the edge: it is off when the edge climbs more than long_jump footprints in range
            rv = math.sqrt((points[v, 0] - origin[0]) ** 2 + (points[v, 1] - origin[1]) ** 2
                           + (points[v, 2] - origin[2]) ** 2)
            rw = math.sqrt((points[w, 0] - origin[0]) ** 2 + (points[w, 1] - origin[1]) ** 2
                           + (points[w, 2] - origin[2]) ** 2)
            long_edge = abs(rw - rv) > long_jump * step * min(rv, rw)
            if fitted[v]:
                off_v = abs(normals[v, 0] * points[w, 0] + normals[v, 1] * points[w, 1]
                            + normals[v, 2] * points[w, 2] - offsets[v]) > sigmas * noise[v] + slack * length
            else:
                off_v = long_edge
            if fitted[w]:
                off_w = abs(normals[w, 0] * points[v, 0] + normals[w, 1] * points[v, 1]
                            + normals[w, 2] * points[v, 2] - offsets[w]) > sigmas * noise[w] + slack * length
            else:
                off_w = long_edge
            if off_v and off_w:
                keep[t] = False
                break
    return keep


def drop_depth_jumps(points, triangles, fit: dn.StationFit, origin) -> np.ndarray:
    """keep (m,) bool for one station's triangles (indices into its points): no depth jumps."""
    triangles = np.ascontiguousarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        return np.ones(0, bool)
    from .scanmesh import angular_step

    points = np.ascontiguousarray(points, np.float64)
    origin = np.asarray(origin, np.float64)
    step = angular_step(points - origin, triangles, sample=20_000)
    return _jump_kernel(points, triangles,
                        np.ascontiguousarray(fit.normals, np.float64), fit.offsets,
                        np.ascontiguousarray(fit.noise, np.float64), fit.fitted,
                        origin, JUMP_SIGMAS, JUMP_EDGE_SLACK,
                        math.cos(math.radians(JUMP_BEAM_DEG)), step, JUMP_UNFITTED_FOOTPRINTS)


#: Rounds of :func:`borrow_planes`: a point up to this many edges from a fitted plane takes it
#: (the band of unfitted points along a crease is about a window wide, 2 half + 1 beams).
BORROW_PASSES = 4
#: Support test: slack for the fitted planes' tilt error, as a share of the longest edge (1 degree).
SUPPORT_TILT_SLACK = 0.0175
#: A denoised point's range error as a share of the scanner's noise: the 5 x 5 Gaussian window
#: averages about 16 beams' worth (1/4); twice that leaves room for the plane's bias.
FITTED_ERROR_SHARE = 0.5
#: Crease edges: an edge whose end planes differ by more than this angle (degrees), each end
#: off the other's plane by more than JUMP_SIGMAS noise sigmas, is split at the planes' crease.
CREASE_MIN_DEG = 30.0
#: ... when the crease point lies within this share of the edge length of its midpoint (a
#: right-angled corner puts it at 0.5) and projects onto the edge's inner 90 %.
CREASE_MAX_REACH = 0.6


#: Plane re-selection near creases (:func:`crease_side_planes`): candidate planes lie this many
#: pixels away along the rows and columns (just outside a 5 x 5 window, so on one side only) ...
RESELECT_REACH = (3, 4, 5)
#: ... a point takes one when it lies within this many noise sigmas of it ...
RESELECT_SIGMAS = 2.0
#: ... and its own plane is tilted from the candidate's by more than this (degrees).
RESELECT_MIN_DEG = 15.0
#: ... and the candidate's plane is that of a whole side: the fitted point two pixels further out
#: is within this angle of it (degrees).
RESELECT_AGREE_DEG = 5.0


def crease_side_planes(points, fit: dn.StationFit, image, *, wrap: bool = False,
                       reach=RESELECT_REACH, sigmas: float = RESELECT_SIGMAS,
                       min_angle_deg: float = RESELECT_MIN_DEG, agree_deg: float = RESELECT_AGREE_DEG):
    """Replace the planes fitted across a crease by the plane of the side each point is on.

    A point up to two pixels from a concave corner has the corner in its 5 x 5 window, and its
    robust fit often settles on a plane tilted 20-35 degrees between the two sides, close to
    perpendicular to the beam, with a scatter near the noise (the near-corner points agree with
    it): the crease test of :func:`split_crease_edges` then sees two similar planes and leaves
    the chamfer (the demo's worst triangles, 60-80 mm off). Points a few pixels further along a
    row or a column have windows on one side only. Each fitted point therefore looks at the
    fitted planes ``reach`` pixels away in the four image directions and takes, of those it lies
    within ``sigmas`` of its noise and that are tilted from its own by more than
    ``min_angle_deg``, the one with the smallest fit scatter, when that scatter is below its
    own (a flat wall's neighbours agree with it and change nothing). A candidate counts only
    when the point two pixels further out has a plane within ``agree_deg`` of it: a plane
    fitted across the crease has no such neighbour (without this check a point beside the
    band took a tilted plane from inside it), and a point keeps its plane when one of those
    whole-side candidates agrees with it.

    Parameters
    ----------
    points : (k, 3) float64
        The station's (denoised) points.
    fit : StationFit
        Of those points.
    image : (rows, cols) int32
        Point index per pixel, -1 where empty.

    Returns
    -------
    normals : (k, 3) float64
        Own or re-selected plane normal (zero where none was fitted).
    source : (k,) int64
        Index of the point whose plane it is (itself where unchanged); the plane passes through
        that point.
    """
    points = np.asarray(points, np.float64)
    normals = fit.normals.astype(np.float64)
    k = len(points)
    source = np.arange(k, dtype=np.int64)
    if k == 0:
        return normals, source
    rows, cols = image.shape
    have = image >= 0
    r_of = np.empty(k, np.int64)
    c_of = np.empty(k, np.int64)
    rr, cc = np.nonzero(have)
    r_of[image[rr, cc]] = rr
    c_of[image[rr, cc]] = cc
    fitted = fit.fitted
    sigma = fit.sigma.astype(np.float64)
    noise = fit.noise.astype(np.float64)
    offsets = fit.offsets
    me = np.flatnonzero(fitted)
    best = source.copy()
    best_sigma = sigma.copy()
    cos_min = math.cos(math.radians(min_angle_deg))
    cos_agree = math.cos(math.radians(agree_deg))
    side = np.zeros(k, bool)

    def along(q, dr, dc):
        """Fitted point (dr, dc) pixels from each of the points q, or -1."""
        r = r_of[q] + dr
        c = c_of[q] + dc
        ok = (r >= 0) & (r < rows)
        if wrap:
            c = c % cols
        else:
            ok &= (c >= 0) & (c < cols)
        j = np.full(len(q), -1, np.int64)
        j[ok] = image[r[ok], c[ok]]
        j[j >= 0] = np.where(fitted[j[j >= 0]], j[j >= 0], -1)
        return j

    for d in reach:
        for sr, sc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            j = along(me, sr * d, sc * d)
            # the candidate's plane must be that of a whole side: the point two pixels further
            # out agrees with it (a plane fitted across the crease does not)
            j2 = along(me, sr * (d + 2), sc * (d + 2))
            ok = (j >= 0) & (j2 >= 0)
            q, j, j2 = me[ok], j[ok], j2[ok]
            nj = normals[j]
            ok = np.einsum("ij,ij->i", nj, normals[j2]) >= cos_agree
            q, j, nj = q[ok], j[ok], nj[ok]
            dist = np.abs(np.einsum("ij,ij->i", nj, points[q]) - offsets[j])
            cos_own = np.einsum("ij,ij->i", nj, normals[q])
            # the own plane agrees with a whole side's: it is one (keep it)
            side[q[cos_own >= cos_agree]] = True
            tilt = cos_own < cos_min
            take = tilt & (dist <= sigmas * noise[q]) & (sigma[j] < best_sigma[q])
            best[q[take]] = j[take]
            best_sigma[q[take]] = sigma[j[take]]
    moved = (best != source) & ~side
    best[~moved] = source[~moved]
    normals[moved] = normals[best[moved]]
    return normals, best


def borrow_planes(positions, triangles, normals, noise, *, sigmas: float = COVER_SIGMAS,
                  passes: int = BORROW_PASSES, anchors=None):
    """Give vertices without a fitted plane the plane of a mesh neighbour they lie on.

    A point within two pixels of a corner often has no trusted plane (its window holds both
    sides), yet it lies on one of them. Each such vertex takes, of its neighbours' planes
    (through the neighbour, along its normal), the one it is closest to, if within ``sigmas``
    noise sigmas; ``passes`` rounds let planes spread that many edges.

    Parameters
    ----------
    positions : (n, 3) float64, triangles : (m, 3) int
    normals : (n, 3) float
        Zero rows where no plane was fitted.
    noise : (n,) float
    anchors : (n, 3) float, optional
        A point on each vertex's own plane (default: the vertex).

    Returns
    -------
    normals : (n, 3) float64
        A copy, with borrowed normals filled in; the plane of vertex ``i`` is the plane with that
        normal through ``anchors[i]``.
    anchors : (n, 3) float64
        A point on each vertex's plane (the vertex itself where it had one).
    """
    positions = np.asarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    normals = np.array(normals, np.float64)
    noise = np.asarray(noise, np.float64)
    anchors = positions.copy() if anchors is None else np.array(anchors, np.float64)
    if len(triangles) == 0:
        return normals, anchors
    a = np.concatenate([triangles.ravel(), np.roll(triangles, -1, axis=1).ravel()])
    b = np.concatenate([np.roll(triangles, -1, axis=1).ravel(), triangles.ravel()])
    for _ in range(int(passes)):
        has = np.abs(normals).sum(1) > 0
        # a vertex with a plane keeps it: only edges from the planeless ones are looked at again
        # (every pass went over all 6 m half-edges)
        open_ = ~has[a]
        a, b = a[open_], b[open_]
        pick = has[b]
        if not pick.any():
            break
        qa, qb = a[pick], b[pick]
        resid = np.abs(np.einsum("ij,ij->i", normals[qb], positions[qa] - anchors[qb]))
        good = resid <= sigmas * np.maximum(noise[qa], 1e-12)
        qa, qb, resid = qa[good], qb[good], resid[good]
        if len(qa) == 0:
            break
        order = np.lexsort((resid, qa))
        first = np.r_[True, qa[order][1:] != qa[order][:-1]]
        take_a, take_b = qa[order][first], qb[order][first]
        normals[take_a] = normals[take_b]
        anchors[take_a] = anchors[take_b]
    return normals, anchors


def split_crease_edges(positions, triangles, normals, noise, *, anchors=None,
                       min_angle_deg: float = CREASE_MIN_DEG, sigmas: float = JUMP_SIGMAS,
                       max_reach: float = CREASE_MAX_REACH):
    """Split the edges that cut a corner at the crease of their end points' fitted planes.

    A mesh whose vertices are measured points chamfers every corner: an edge from a wall to
    the ceiling runs up to half its length inside the room, and a triangle on it is off the
    surface by up to a quarter of an edge (8 cm at 17 m on the demo scan, the mesh's worst error).
    Each end of such an edge lies on a fitted plane the other end is far from; the corner itself
    is on both planes. The edge is split at the point of the planes' intersection line nearest
    the edge's midpoint, and every triangle on a split edge is cut into two to four (the usual
    red-green patterns), so both sides end on the crease.

    Parameters
    ----------
    positions : (n, 3) float64
    triangles : (m, 3) int
        Counter-clockwise.
    normals : (n, 3) float
        Fitted plane normal per vertex (unit; zero where none was fitted).
    noise : (n,) float
        Range-noise sigma at each vertex (the depth-jump tolerance).
    anchors : (n, 3) float, optional
        A point on each vertex's plane (default: the vertex; see :func:`borrow_planes`).

    Returns
    -------
    positions : (n + s, 3) float64
        The inputs, then the ``s`` crease points.
    triangles : (m', 3) int32
        Same orientation.
    parent : (s,) int64
        For each crease point, the edge end it takes its attributes from (the nearer end).
    """
    positions = np.asarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    normals = np.asarray(normals, np.float64)
    noise = np.asarray(noise, np.float64)
    n = len(positions)
    empty = (positions, triangles.astype(np.int32), np.zeros(0, np.int64))
    if len(triangles) == 0:
        return empty
    anchors = positions if anchors is None else np.asarray(anchors, np.float64)
    # a loose first pass per half-edge (a numba loop, no (3m, 3) temporaries) keeps the few
    # edges that may cut a corner; the exact test below then runs on those only. At 4 M points
    # sorting every edge and testing it took 19.6 s of a 130 s fusion.
    maybe = _crease_candidates(triangles, np.ascontiguousarray(positions),
                               np.ascontiguousarray(normals), np.ascontiguousarray(anchors),
                               np.ascontiguousarray(noise), float(sigmas),
                               math.cos(math.radians(min_angle_deg)))
    a = triangles.ravel()
    b = np.roll(triangles, -1, axis=1).ravel()
    pick = np.flatnonzero(maybe.ravel())
    lo, hi = np.minimum(a[pick], b[pick]), np.maximum(a[pick], b[pick])
    codes = np.unique(lo * n + hi)
    u, v = codes // n, codes % n
    nu, nv = normals[u], normals[v]
    has = (np.abs(nu).sum(1) > 0) & (np.abs(nv).sum(1) > 0)
    c = np.einsum("ij,ij->i", nu, nv)
    pu, pv = positions[u], positions[v]
    du = np.einsum("ij,ij->i", nu, anchors[u])
    dv = np.einsum("ij,ij->i", nv, anchors[v])
    off_v = np.abs(np.einsum("ij,ij->i", nu, pv) - du) > sigmas * noise[u]
    off_u = np.abs(np.einsum("ij,ij->i", nv, pu) - dv) > sigmas * noise[v]
    cand = np.flatnonzero(has & off_u & off_v & (np.abs(c) < math.cos(math.radians(min_angle_deg))))
    if len(cand) == 0:
        return empty
    # nearest point to the midpoint m on both planes: x = m + s nu + t nv with
    # [1 c; c 1] [s t] = [du - nu.m, dv - nv.m]
    m = 0.5 * (pu[cand] + pv[cand])
    cc = c[cand]
    r1 = du[cand] - np.einsum("ij,ij->i", nu[cand], m)
    r2 = dv[cand] - np.einsum("ij,ij->i", nv[cand], m)
    det = 1.0 - cc * cc
    s = (r1 - cc * r2) / det
    t = (r2 - cc * r1) / det
    x = m + s[:, None] * nu[cand] + t[:, None] * nv[cand]
    e = pv[cand] - pu[cand]
    length2 = np.einsum("ij,ij->i", e, e)
    along = np.einsum("ij,ij->i", x - pu[cand], e) / np.maximum(length2, 1e-300)
    reach2 = np.einsum("ij,ij->i", x - m, x - m)
    ok = (reach2 <= max_reach ** 2 * length2) & (along > 0.05) & (along < 0.95) & np.isfinite(x).all(1)
    cand, x, along = cand[ok], x[ok], along[ok]
    if len(cand) == 0:
        return empty
    split = np.full(len(codes), -1, np.int64)
    split[cand] = n + np.arange(len(cand))
    parent = np.where(along <= 0.5, u[cand], v[cand])
    # crease vertex on edge k = (c_k, c_k+1), or -1 (codes are sorted and unique)
    sx = np.full(len(a), -1, np.int64)
    sx[pick] = split[np.searchsorted(codes, lo * n + hi)]
    sx = sx.reshape(-1, 3)
    count = (sx >= 0).sum(axis=1)
    rows = np.arange(len(triangles))
    out = [triangles[count == 0]]

    def rolled(sel, k):
        """Corners and crease points of the triangles ``sel`` rotated so edge k comes first."""
        idx = (k[:, None] + np.arange(3)) % 3
        return (np.take_along_axis(triangles[sel], idx, axis=1),
                np.take_along_axis(sx[sel], idx, axis=1))

    one = rows[count == 1]
    if len(one):
        cs, xs = rolled(one, np.argmax(sx[one] >= 0, axis=1))
        out += [np.column_stack([cs[:, 0], xs[:, 0], cs[:, 2]]),
                np.column_stack([xs[:, 0], cs[:, 1], cs[:, 2]])]
    two = rows[count == 2]
    if len(two):
        # the unsplit edge first: edges 1 (c1 c2) and 2 (c2 c0) carry x1 and x2
        cs, xs = rolled(two, np.argmin(sx[two] >= 0, axis=1))
        out += [np.column_stack([xs[:, 1], cs[:, 2], xs[:, 2]]),
                np.column_stack([cs[:, 0], cs[:, 1], xs[:, 1]]),
                np.column_stack([cs[:, 0], xs[:, 1], xs[:, 2]])]
    three = rows[count == 3]
    if len(three):
        cs, xs = triangles[three], sx[three]
        out += [np.column_stack([cs[:, 0], xs[:, 0], xs[:, 2]]),
                np.column_stack([xs[:, 0], cs[:, 1], xs[:, 1]]),
                np.column_stack([xs[:, 2], xs[:, 1], cs[:, 2]]),
                np.column_stack([xs[:, 0], xs[:, 1], xs[:, 2]])]
    return (np.concatenate([positions, x]), np.concatenate(out).astype(np.int32), parent)


@njit(cache=True)
def _crease_candidates(triangles, positions, normals, anchors, noise, sigmas, cos_min):
    """(m, 3) bool: half-edge (c_k, c_k+1) may pass :func:`split_crease_edges`' test.

    The same test with a relative margin of 1e-6, so rounding differences to the exact numpy
    test there can only add candidates, never lose one.
    """
    m = len(triangles)
    out = np.zeros((m, 3), np.bool_)
    for t in range(m):
        for k in range(3):
            u = triangles[t, k]
            v = triangles[t, (k + 1) % 3]
            if (normals[u, 0] == 0.0 and normals[u, 1] == 0.0 and normals[u, 2] == 0.0) or \
                    (normals[v, 0] == 0.0 and normals[v, 1] == 0.0 and normals[v, 2] == 0.0):
                continue
            c = normals[u, 0] * normals[v, 0] + normals[u, 1] * normals[v, 1] + normals[u, 2] * normals[v, 2]
            if abs(c) >= cos_min + 1e-6:
                continue
            off_v = abs(normals[u, 0] * (positions[v, 0] - anchors[u, 0])
                        + normals[u, 1] * (positions[v, 1] - anchors[u, 1])
                        + normals[u, 2] * (positions[v, 2] - anchors[u, 2]))
            off_u = abs(normals[v, 0] * (positions[u, 0] - anchors[v, 0])
                        + normals[v, 1] * (positions[u, 1] - anchors[v, 1])
                        + normals[v, 2] * (positions[u, 2] - anchors[v, 2]))
            slack_u = 1e-6 * (1.0 + abs(positions[v, 0]) + abs(positions[v, 1]) + abs(positions[v, 2])
                              + abs(anchors[u, 0]) + abs(anchors[u, 1]) + abs(anchors[u, 2]))
            slack_v = 1e-6 * (1.0 + abs(positions[u, 0]) + abs(positions[u, 1]) + abs(positions[u, 2])
                              + abs(anchors[v, 0]) + abs(anchors[v, 1]) + abs(anchors[v, 2]))
            if off_v > sigmas * noise[u] - slack_u and off_u > sigmas * noise[v] - slack_v:
                out[t, k] = True
    return out


def unsupported_triangles(positions, triangles, normals, anchors, noise, *, sigmas: float = JUMP_SIGMAS,
                          error=None, tilt_slack: float = SUPPORT_TILT_SLACK):
    """(m,) bool: triangles off every plane their corners measured, by more than the noise allows.

    The centroid and the edge midpoints of each triangle are compared with the planes of its
    corners (fitted or borrowed, :func:`borrow_planes`); each such point takes its distance to
    the nearest of those planes. A triangle whose worst point is off by more than its own error
    allows is not what any of its corners saw: it cuts a corner that is finer than the beam
    spacing (a marker on a wall, a grazing soffit meeting a wall) and is better left out than
    kept as a chamfer. Triangles without any corner plane are kept.

    The allowance of a probe point ``sum_k w_k p_k`` is ``sigmas`` times its own error,
    ``sqrt(sum_k (w_k e_k)^2)`` for the corners' position errors ``e_k`` (a denoised corner is
    known better than the scanner's noise, a raw one only to it), plus ``tilt_slack`` times the
    longest edge for the planes' own tilt error. A fixed ``sigmas`` x noise would let chamfers
    of up to 9 cm through at the demo's 23 m ranges (noise 22.6 mm).

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
    normals : (n, 3) float
        Plane normal per vertex, zero where none.
    anchors : (n, 3) float
        A point on each vertex's plane.
    noise : (n,) float
        The scanner's range noise at each vertex.
    error : (n,) float, optional
        Position error of each vertex along the surface normal (default: ``noise``).
    """
    triangles = np.ascontiguousarray(triangles, np.int64).reshape(-1, 3)
    out = np.zeros(len(triangles), np.bool_)
    error = noise if error is None else error
    if len(triangles):
        _unsupported_kernel(np.ascontiguousarray(positions, np.float64), triangles,
                            np.ascontiguousarray(normals, np.float64),
                            np.ascontiguousarray(anchors, np.float64),
                            np.ascontiguousarray(error, np.float64), float(sigmas),
                            float(tilt_slack), out)
    return out


@njit(cache=True, parallel=True)
def _unsupported_kernel(positions, triangles, normals, anchors, error, sigmas, tilt_slack, out):
    """out[t]: see :func:`unsupported_triangles` (a numpy version took 8 s of 33 on the demo)."""
    probe = np.array([[1.0, 1.0, 1.0], [1.5, 1.5, 0.0], [0.0, 1.5, 1.5], [1.5, 0.0, 1.5]]) / 3.0
    for t in prange(len(triangles)):
        planes = 0
        longest = 0.0
        for k in range(3):
            v = triangles[t, k]
            w = triangles[t, (k + 1) % 3]
            if normals[v, 0] != 0.0 or normals[v, 1] != 0.0 or normals[v, 2] != 0.0:
                planes += 1
            longest = max(longest, math.sqrt((positions[w, 0] - positions[v, 0]) ** 2
                                             + (positions[w, 1] - positions[v, 1]) ** 2
                                             + (positions[w, 2] - positions[v, 2]) ** 2))
        if planes == 0:
            continue
        off = False
        for q in range(4):
            x = y = z = 0.0
            var = 0.0
            for k in range(3):
                v = triangles[t, k]
                x += probe[q, k] * positions[v, 0]
                y += probe[q, k] * positions[v, 1]
                z += probe[q, k] * positions[v, 2]
                var += (probe[q, k] * error[v]) ** 2
            nearest = np.inf
            for k in range(3):
                v = triangles[t, k]
                nx, ny, nz = normals[v, 0], normals[v, 1], normals[v, 2]
                if nx == 0.0 and ny == 0.0 and nz == 0.0:
                    continue
                d = abs(nx * (x - anchors[v, 0]) + ny * (y - anchors[v, 1]) + nz * (z - anchors[v, 2]))
                nearest = min(nearest, d)
            if nearest > sigmas * math.sqrt(var) + tilt_slack * longest:
                off = True
                break
        out[t] = off


def fuse_scan_set(scan_set: ScanSet, *, denoise: bool = True, window: int = 2,
                  remove_overlap: bool = True, average: bool = True,
                  close_holes: int = DROPOUT_HOLE_EDGES, split_creases: bool = True,
                  reselect_planes: bool = True,
                  mesh_options: dict | None = None, progress=None):
    """Mesh a multi-station scan set into one surface (see the module docstring).

    Parameters
    ----------
    scan_set : ScanSet
        Not modified.
    denoise : bool
        Move each structured station's points along their beams onto their fitted planes
        (:func:`addon.core.denoise.denoise_grid`). The planes are fitted either way.
    window : int
        Half-width of the denoising window in pixels (2: 5 x 5).
    remove_overlap : bool
        Where stations overlap keep the better measurement's triangles only.
    average : bool
        Move kept points towards the other stations' planes by their share of the confidence.
    close_holes : int
        Close holes with at most this many border edges after meshing (0 keeps every hole).
    split_creases : bool
        Split the edges that cut a corner at the crease of their ends' fitted planes
        (:func:`split_crease_edges`), so corners stay sharp instead of chamfered.
    reselect_planes : bool
        Before that, give the points whose plane was fitted across a crease the plane of the
        side they are on (:func:`crease_side_planes`).
    mesh_options : dict or None
        Keyword options of :func:`addon.core.scanmesh.mesh_station` (``max_edge_factor``,
        ``max_incidence_deg``, ``use_grid``, ``max_edge_length``, ``projection``).
    progress : callable(fraction: float, message: str), optional
        Called as stations are done (:mod:`addon.core.progress`).

    Returns
    -------
    positions : (n', 3) float64
        Output vertices: input points moved along their beams, then the crease points
        (``split_creases``), which take the attributes of the nearer end of their edge.
    triangles : (m, 3) int32
        Facing the scanners.
    birth_vertex : (n',) int32
        Index in ``scan_set.positions`` of each vertex.
    report : FusionReport

    Raises
    ------
    ValueError
        Bad positions, or no station gives a triangle (the message says why per station).
    """
    from .holes import close_small_holes
    from .scanmesh import check_scan_positions, mesh_station

    positions = check_scan_positions(scan_set)
    scans = scan_set.scans or [Scan("points", np.eye(4), np.zeros(3), 0, len(positions))]
    for scan in scans:
        check_pose(scan, scan_set.source or "scan")
    options = dict(mesh_options or {})
    report = FusionReport()
    moved = positions.copy()
    fits, grids, images, lists = [], [], [], []
    for scan in scans:
        fit = grid = image = neighbours = None
        if scan.n_points >= 3:
            try:
                # the planes are fitted even without denoising: ownership and the depth-jump
                # test need them
                fit, grid, image, neighbours = _station_parts(scan_set, positions, scan, window)
            except ValueError as exc:
                report.notes.append(f"station {scan.name!r}: not denoised ({exc})")
        if fit is not None and denoise:
            moved[scan.start:scan.stop] = fit.positions
            report.n_denoised += int(fit.fitted.sum())
        fits.append(fit)
        grids.append(grid)
        images.append(image)
        lists.append(neighbours)

    # mesh each station on its denoised points
    local_tris, problems = [], []
    total = max(1, sum(s.n_points for s in scans))
    done = 0
    for k, scan in enumerate(scans):
        points = moved[scan.start:scan.stop]
        try:
            tris = mesh_station(points, scan, **options)
        except ValueError as exc:
            problems.append(f"station {scan.name!r}: {exc}")
            tris = np.zeros((0, 3), np.int64)
        if len(tris) and fits[k] is not None and fits[k].fitted.any():
            keep = drop_depth_jumps(points, tris, fits[k], scan.origin)
            report.n_jump_triangles += int((~keep).sum())
            tris = tris[keep]
        if len(tris) == 0 and scan.n_points >= 3 and not any(p.startswith(f"station {scan.name!r}") for p in problems):
            problems.append(f"station {scan.name!r}: every triangle was filtered out")
        local_tris.append(tris)
        done += scan.n_points
        if progress is not None:
            progress(0.8 * done / total, f"station {scan.name} denoised and meshed")

    # ownership: who has the better measurement where stations overlap
    owned = np.ones(len(positions), bool)
    weights = []
    for k, scan in enumerate(scans):
        fit = fits[k]
        if fit is None:
            weights.append(None)
            continue
        w = np.where(fit.fitted, confidence(moved[scan.start:scan.stop], fit.normals, scan.origin), 0.0)
        # a point without a fitted plane (clutter, a lone return) is the worst measurement of
        # its spot: any station with a plane there takes it over
        beams = moved[scan.start:scan.stop] - np.asarray(scan.origin, np.float64)
        r2 = np.maximum(np.einsum("ij,ij->i", beams, beams), 1e-300)
        w_unfitted = UNFITTED_CONFIDENCE / r2
        if images[k] is not None:
            # the normals carry noise: where two stations see a spot about equally well the
            # raw confidences would hand it to either at random, point by point, and leave a
            # speckle of both stations' triangles (a second layer); a box mean over the range
            # image makes the owner regions whole
            w = np.where(fit.fitted, smooth_on_image(w, fit.fitted, images[k], OWNER_SMOOTHING), 0.0)
        elif lists[k] is not None:
            for _ in range(OWNER_SMOOTHING):       # about as far as the box mean reaches
                w = np.where(fit.fitted, smooth_on_lists(w, fit.fitted, *lists[k]), 0.0)
        weights.append(np.where(fit.fitted, w, w_unfitted))
    n_stations = len(scans)
    usable = [k for k in range(n_stations) if weights[k] is not None and len(local_tris[k])]
    if remove_overlap and len(usable) > 1:
        from .spacing import nearest_neighbour_spacing
        from .spatial_grid import build_point_index

        cos_normal = math.cos(math.radians(COVER_NORMAL_DEG))
        indices = {}      # point index of each station without an angular grid, built once
        for a in usable:
            sa = scans[a]
            pa = moved[sa.start:sa.stop]
            fa = fits[a]
            wa = weights[a]
            best_other = np.zeros(len(pa))
            best_dist = np.zeros(len(pa))
            for b in usable:
                if b == a:
                    continue
                gb, fb = grids[b], fits[b]
                wb = np.empty(len(pa))
                db = np.empty(len(pa))
                if gb is None:
                    if b not in indices:
                        pb = moved[scans[b].start:scans[b].stop]
                        reach = np.full(len(pb), COVER_SPACINGS * nearest_neighbour_spacing(pb))
                        radius = max(float(reach[0]), 1e-9)
                        indices[b] = (build_point_index(pb, radius), radius, reach)
                    wb, db = _cover_nearest(pa, fa.normals.astype(np.float64), fa.noise.astype(np.float64),
                                            wa, indices[b][0], indices[b][1], indices[b][2],
                                            moved[scans[b].start:scans[b].stop],
                                            fb.normals.astype(np.float64), fb.offsets,
                                            fb.noise.astype(np.float64), weights[b], fb.fitted,
                                            COVER_SIGMAS, cos_normal)
                else:
                    _cover_kernel(pa, fa.normals.astype(np.float64), fa.noise.astype(np.float64), wa,
                                  gb.origin, gb.rotation, gb.az0, gb.step_az, gb.el0, gb.step_el,
                                  gb.wrap, images[b], moved[scans[b].start:scans[b].stop],
                                  fb.normals.astype(np.float64), fb.offsets, fb.noise.astype(np.float64),
                                  weights[b], fb.fitted, COVER_SIGMAS, cos_normal, wb, db)
                # ties go to the earlier station, so exactly one owns a shared region
                better = (wb > wa) | ((wb == wa) & (wb > 0) & (b < a))
                owned[sa.start:sa.stop] &= ~better
                if average:
                    take = (wb > 0) & ~better & fa.fitted
                    # accumulate the weighted pull of every covering station
                    best_dist[take] += wb[take] * db[take]
                    best_other[take] += wb[take]
            if average:
                pull = (best_other > 0) & owned[sa.start:sa.stop]
                if pull.any():
                    # move along the own beam so the distance to the others' planes shrinks by
                    # their share of the total confidence (signed distance d along their normal)
                    beams = pa[pull] - np.asarray(sa.origin, np.float64)
                    ranges = np.linalg.norm(beams, axis=1)
                    u = beams / ranges[:, None]
                    n = fa.normals[pull].astype(np.float64)
                    cos = np.abs(np.einsum("ij,ij->i", u, n))
                    share = best_other[pull] / (best_other[pull] + wa[pull])
                    mean_d = best_dist[pull] / best_other[pull]
                    # the other plane's normal faces its own scanner; project the shift onto
                    # the beam through the own normal (both normals agree within 60 degrees)
                    # d > 0: in front of the other plane (towards the scanners), so the point
                    # moves away from its own scanner, t = share * d / |cos|
                    step = share * mean_d / np.maximum(cos, 0.2)
                    pa_new = pa[pull] + step[:, None] * u
                    idx = np.flatnonzero(pull) + sa.start
                    moved[idx] = pa_new
                    report.n_averaged += int(pull.sum())
            report.n_redundant_points += int((~owned[sa.start:sa.stop]).sum())

    parts = []
    for k, scan in enumerate(scans):
        tris = local_tris[k] + scan.start
        if remove_overlap and len(tris):
            count = owned[tris].sum(axis=1)
            keep = count >= 2
            report.n_redundant_triangles += int((~keep).sum())
            tris = tris[keep]
        parts.append(tris)
        report.stations.append({"name": scan.name, "points": scan.n_points, "triangles": len(tris),
                                "denoised": 0 if fits[k] is None else int(fits[k].fitted.sum()),
                                "angular_grid": grids[k] is not None})
    triangles = np.concatenate(parts) if parts else np.zeros((0, 3), np.int64)
    if len(triangles) == 0:
        where = scan_set.source or "scan"
        raise ValueError(f"{where}: no triangles: " + "; ".join(problems or ["no station has points"]))
    report.notes.extend(problems)
    used_mask = np.zeros(len(positions), bool)
    used_mask[triangles.ravel()] = True
    used = np.flatnonzero(used_mask).astype(np.int32)
    new_index = (np.cumsum(used_mask, dtype=np.int64) - 1).astype(np.int32)
    out_positions = moved[used]
    out_triangles = new_index[triangles]
    if close_holes and close_holes >= 3:
        out_triangles, n_closed = close_small_holes(out_positions, out_triangles, int(close_holes))
        report.n_holes_closed = int(n_closed)
    if split_creases:
        normals = np.zeros((len(positions), 3))
        noise = np.zeros(len(positions))
        fitted_all = np.zeros(len(positions), bool)
        plane_anchor = moved.copy()
        for k, scan in enumerate(scans):
            # range-image windows surround their point; k nearest points of a scan sampled
            # more densely along one axis than the other can be nearly collinear, a plane
            # good for moving the point along its beam but with a normal too loose to place
            # a corner (measured: crease points 42 mm off the room's corners). So only grid
            # stations' planes place corners.
            if fits[k] is not None and images[k] is not None:
                if reselect_planes:
                    nk, src_k = crease_side_planes(fits[k].positions, fits[k], images[k],
                                                   wrap=grids[k].wrap if grids[k] is not None else False)
                    normals[scan.start:scan.stop] = nk
                    plane_anchor[scan.start:scan.stop] = moved[scan.start + src_k]
                    report.n_reselected_planes += int((src_k != np.arange(len(src_k))).sum())
                else:
                    normals[scan.start:scan.stop] = fits[k].normals
                noise[scan.start:scan.stop] = fits[k].noise
                fitted_all[scan.start:scan.stop] = fits[k].fitted
        normals, anchors = borrow_planes(out_positions, out_triangles, normals[used], noise[used],
                                         anchors=plane_anchor[used])
        out_positions, out_triangles, parent = split_crease_edges(
            out_positions, out_triangles, normals, noise[used], anchors=anchors)
        used = np.concatenate([used, used[parent]]).astype(np.int32)
        report.n_crease_points = int(len(parent))
        normals = np.concatenate([normals, np.zeros((len(parent), 3))])
        anchors = np.concatenate([anchors, out_positions[len(anchors):]])
        noise_out = np.concatenate([noise[used[:len(used) - len(parent)]], noise[used[len(used) - len(parent):]]])
        # denoised points and the crease points (on two fitted planes) are known to a share of
        # the noise, raw ones only to it
        fitted_out = np.concatenate([fitted_all[used[:len(used) - len(parent)]],
                                     np.ones(len(parent), bool)])
        error = noise_out * np.where(fitted_out, FITTED_ERROR_SHARE, 1.0)
        off = unsupported_triangles(out_positions, out_triangles, normals, anchors, noise_out, error=error)
        report.n_unsupported_triangles = int(off.sum())
        out_triangles = out_triangles[~off]
    if progress is not None:
        progress(1.0, "stations fused")
    return out_positions, np.ascontiguousarray(out_triangles, dtype=np.int32), used, report


# --- measuring: second layers ---------------------------------------------------------------------

@njit(cache=True, parallel=True)
def _layer_kernel(samples, sample_tri, normals, reach, triangles, v0, e1, e2, lo, cell, dims,
                  cell_start, cell_items, out):
    """out[s] = True when the normal segment of sample s meets a triangle not touching its own."""
    from_tri = triangles
    for s in prange(len(samples)):
        out[s] = False
        own = sample_tri[s]
        a, b, c = from_tri[own, 0], from_tri[own, 1], from_tri[own, 2]
        for side in (1.0, -1.0):
            dx, dy, dz = side * normals[s, 0], side * normals[s, 1], side * normals[s, 2]
            t_start = 1e-9 * (1.0 + reach[s])
            for _ in range(8):          # step past triangles of the own 1-ring
                t, tri = _trace(samples[s, 0], samples[s, 1], samples[s, 2], dx, dy, dz, t_start,
                                reach[s], v0, e1, e2, lo, cell, dims, cell_start, cell_items)
                if tri < 0:
                    break
                touches = False
                for k in range(3):
                    w = from_tri[tri, k]
                    if w == a or w == b or w == c:
                        touches = True
                if not touches:
                    out[s] = True
                    break
                t_start = t + 1e-9 * (1.0 + reach[s])
            if out[s]:
                break


def double_layer_fraction(positions, triangles, thickness, *, n_samples: int = 200_000,
                          seed: int = 0) -> float:
    """Fraction of a mesh's area that has another layer of the same mesh close along its normal.

    Random points are drawn on the triangles by area; from each a segment runs both ways along
    its triangle's normal, ``thickness`` long each way. A sample is on a double layer when the
    segment crosses a triangle that shares no corner with its own (so the own triangle's
    neighbours on a bent surface do not count). Two overlapping scans of one wall, not zipped,
    give about the overlap's share of the area; one clean surface gives (nearly) 0.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
    thickness : float or (m,) float
        Search distance along the normal (e.g. 3 sigma of the range noise), per triangle or one.
    n_samples : int
        Sample count (the result's standard error is about sqrt(f (1 - f) / n_samples)).
    seed : int

    Returns
    -------
    float in [0, 1]
    """
    from .spatial_grid import build_grid

    positions = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        return 0.0
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    if not area2.sum() > 0:
        return 0.0
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(triangles), size=int(n_samples), p=area2 / area2.sum())
    r1, r2 = rng.random(len(pick)), rng.random(len(pick))
    flip = r1 + r2 > 1.0
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    samples = a[pick] + r1[:, None] * (b - a)[pick] + r2[:, None] * (c - a)[pick]
    normals = cross[pick] / area2[pick, None]
    reach = np.broadcast_to(np.asarray(thickness, dtype=np.float64), (len(triangles),))[pick]
    grid = build_grid(positions, triangles)
    out = np.zeros(len(pick), np.bool_)
    _layer_kernel(np.ascontiguousarray(samples), pick.astype(np.int64), np.ascontiguousarray(normals),
                  np.ascontiguousarray(reach), triangles, grid.v0, grid.e1, grid.e2, grid.lo,
                  grid.cell, grid.dims, grid.cell_start, grid.cell_items, out)
    return float(out.mean())
