"""Framing: how much of a frame a scan covers from a camera (:func:`frame_coverage`), the
distance that keeps it whole in frame (:func:`fit_distance`) or gives it :data:`COVER_GOAL`
of the frame (:func:`cover_distance`), and the side it reads best from (:func:`readable_side`).
"""

from __future__ import annotations

import math

import numpy as np

from .clearance_check import _nearest, default_margin, near_clip
from .site import Site

SENSOR_WIDTH = 36.0                 # mm, Blender's default camera (sensor fit AUTO)


def _tan_half_fov(lens: float, aspect: float) -> tuple[float, float]:
    """tan of half the horizontal and vertical field of view (sensor fit AUTO, landscape)."""
    th = SENSOR_WIDTH / 2 / lens
    return th, th / aspect


def _basis(forward):
    """(right, up, forward) unit rows for view directions (k, 3), world up +Z."""
    forward = forward / np.linalg.norm(forward, axis=1, keepdims=True)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    bad = np.linalg.norm(right, axis=1) < 1e-9
    right[bad] = [1.0, 0.0, 0.0]
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    return right, np.cross(right, forward), forward


def fit_distance(points, target, directions, lens: float = 35.0, aspect: float = 16 / 9,
                 fill: float = 0.85, keep: float = 97.0) -> np.ndarray:
    """Distance from ``target`` along ``-directions`` at which every point fits in the frame.

    Parameters
    ----------
    points : (n, 3)
    target : (3,) the point the camera looks at
    directions : (k, 3) view directions (camera -> target)
    fill : fraction of the half-frame the points may use
    keep : percentile of the points that must fit (stray points of a scan may fall outside)

    Returns
    -------
    (k,) float64 distances
    """
    rel = np.asarray(points, np.float64) - np.asarray(target, np.float64)
    right, up, fwd = _basis(np.asarray(directions, np.float64).reshape(-1, 3))
    th, tv = _tan_half_fov(lens, aspect)
    out = np.empty(len(fwd))
    for i in range(len(fwd)):
        x, y, z = rel @ right[i], rel @ up[i], rel @ fwd[i]
        # a point at depth t + z must satisfy |x| <= (t + z) * th * fill (and y likewise)
        need = np.maximum(np.abs(x) / (th * fill), np.abs(y) / (tv * fill)) - z
        out[i] = np.percentile(need, keep) if keep < 100 else need.max()
    return out


def frame_coverage(points, footprints, eye, target, lens: float = 35.0, aspect: float = 16 / 9,
                   res: tuple[int, int] = (128, 72), normals=None) -> float:
    """Estimated share of the frame the scan covers, seen from ``eye`` looking at ``target``.

    points : (n, 3); footprints : (n,) side of each point's square of surface
    (:func:`point_footprints`); normals : (n, 3) or None, unit surface normals, zero where
    unknown (:func:`point_normals`). Each point is drawn as a square into a ``res`` grid, of the
    area its patch of surface shows at its depth (foreshortened by the angle to its normal, so a
    surface seen edge-on covers little); the covered share of the grid is returned. Points
    behind the camera count for nothing.
    """
    w, h = res
    rel = np.asarray(points, np.float64) - np.asarray(eye, np.float64)
    right, up, fwd = _basis((np.asarray(target, np.float64) - np.asarray(eye, np.float64))[None])
    z = rel @ fwd[0]
    front = z > 1e-6
    if not front.any():
        return 0.0
    z = z[front]
    th, tv = _tan_half_fov(lens, aspect)
    # pixel coordinates; a square of side f at depth z spans f / (2 z th) * w pixels
    px = (rel[front] @ right[0] / (z * th) + 1) * (w / 2)
    py = (rel[front] @ up[0] / (z * tv) + 1) * (h / 2)
    side = np.asarray(footprints, np.float64)[front]
    if normals is not None:
        n = np.asarray(normals, np.float64)[front]
        known = (n * n).sum(1) > 0.5
        ray = rel[front] / np.linalg.norm(rel[front], axis=1, keepdims=True)
        cos = np.abs((n * ray).sum(1))
        side = side * np.sqrt(np.where(known, np.maximum(cos, 0.05), 1.0))
    half = side / (2 * z * th) * (w / 2) / 2
    x0 = np.clip(np.floor(px - half), 0, w).astype(np.int64)
    x1 = np.clip(np.floor(px + half) + 1, 0, w).astype(np.int64)
    y0 = np.clip(np.floor(py - half), 0, h).astype(np.int64)
    y1 = np.clip(np.floor(py + half) + 1, 0, h).astype(np.int64)
    ok = (x1 > x0) & (y1 > y0)
    if not ok.any():
        return 0.0
    x0, x1, y0, y1 = x0[ok], x1[ok], y0[ok], y1[ok]
    # union of rectangles by a 2-D difference array
    stride = w + 1
    corners = np.concatenate([y0 * stride + x0, y0 * stride + x1, y1 * stride + x0, y1 * stride + x1])
    signs = np.repeat(np.array([1.0, -1.0, -1.0, 1.0]), len(x0))
    acc = np.bincount(corners, signs, (h + 1) * stride).reshape(h + 1, stride)
    covered = acc.cumsum(0).cumsum(1)[:h, :w] > 0.5
    return float(covered.mean())


COVER_GOAL = 0.4        # estimated share of the frame a generated shot gives the scan (at least)
FIT_STEPS = 24          # candidate distances between the whole-scan fit and a tenth of it


def _cover_sample(site: Site, n: int = 20_000, seed: int = 1):
    """A random subset of the site's points with their footprints (grown so the subset covers
    what the whole sample does) and normals, for coverage estimates."""
    pts, fp, nrm = site.points, site.footprints, site.normals
    if len(pts) > n:
        pick = np.random.default_rng(seed).choice(len(pts), n, replace=False)
        pts, fp, nrm = pts[pick], fp[pick] * math.sqrt(len(pts) / n), nrm[pick]
    return pts, fp, nrm


def cover_distance(site: Site, target, directions, far, lens: float = 35.0, aspect: float = 16 / 9,
                   goal: float = COVER_GOAL, limit: float | None = None, with_cover: bool = False):
    """(k,) the farthest distance, at most ``far`` (k,), from which the scan covers ``goal`` of
    the frame (:func:`frame_coverage`) looking at ``target`` along ``directions`` (k, 3);
    ``with_cover``: also the (k,) coverage estimated there.

    Candidates run from ``far`` down to a tenth of it; a camera closer than ``limit`` (default:
    the clearance check's near clip plus margin, doubled) to a point is not a candidate, nor
    are the ones nearer the target behind it (they would be inside the scan). Where no
    candidate reaches the goal, the one with the best coverage is taken.
    """
    pts, fp, nrm = _cover_sample(site)
    diag = site.diagonal
    if limit is None:
        limit = 2 * (near_clip(diag) + default_margin(diag))
    target = np.asarray(target, np.float64)
    dirs = np.asarray(directions, np.float64).reshape(-1, 3)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    far = np.broadcast_to(np.asarray(far, np.float64), (len(dirs),))
    out = far.copy()
    got = np.zeros(len(dirs))
    for i, d in enumerate(dirs):
        best, best_cover = far[i], -1.0
        for dist in far[i] * np.geomspace(1.0, 0.1, FIT_STEPS):
            eye = target - dist * d
            if _nearest(eye[None], pts)[0] < limit:
                break           # this close the camera would touch (or enter) the scan
            cover = frame_coverage(pts, fp, eye, target, lens, aspect, normals=nrm)
            if cover > best_cover:
                best, best_cover = dist, cover
            if cover >= goal:
                break
        out[i], got[i] = best, max(best_cover, 0.0)
    return (out, got) if with_cover else out


def _view_dirs(angles, elevation_deg: float) -> np.ndarray:
    """(k, 3) view directions (camera -> centre) from azimuths (k,) radians, looking down."""
    el = math.radians(elevation_deg)
    return np.stack([-np.cos(angles) * math.cos(el), -np.sin(angles) * math.cos(el),
                     np.full(len(angles), -math.sin(el))], 1)


def _far_distance(site: Site, dirs, lens: float, aspect: float, fill: float) -> float:
    """The orbit distance that keeps the dense part of the scan whole in frame: between the
    typical and the widest view, so the scan fills the frame and at worst touches its edges
    from its widest side."""
    fits = fit_distance(site.core, site.centre, dirs, lens, aspect, fill)
    return max(float(0.5 * (np.median(fits) + fits.max())), 1e-3 + 0.05 * site.diagonal)


def readable_side(site: Site, elevation_deg: float, lens: float = 35.0, aspect: float = 16 / 9,
                  fill: float = 0.9, width: float = 90.0, n: int = 24):
    """Azimuth (degrees) of the middle of the ``width``-degree arc from which the scan reads
    best, or None when it reads from every side.

    From ``n`` azimuths round the centre, the nearest clear camera that gives the scan
    :data:`COVER_GOAL` of the frame is sought (:func:`cover_distance`). Where every side gets
    there, a full turn works; else (a single range image seen edge-on, a scan line on a floor)
    the arc whose worst view covers most is chosen.
    """
    angles = -0.5 * math.pi + np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    dirs = _view_dirs(angles, elevation_deg)
    far = _far_distance(site, dirs, lens, aspect, fill)
    _, cover = cover_distance(site, site.centre, dirs, far, lens, aspect, with_cover=True)
    if cover.min() >= COVER_GOAL:
        return None
    k = max(1, int(round(width / 360.0 * n)))
    window = np.array([cover[(i + np.arange(k + 1)) % n].min() for i in range(n)])
    best = int(np.argmax(window))
    return math.degrees(angles[best]) + width / 2


def _orbit_geometry(site: Site, elevation_deg: float, lens: float, aspect: float, fill: float,
                    angles):
    """(radius, camera height) of an orbit at this elevation: one distance for every angle,
    the nearest of those from which the scan covers :data:`COVER_GOAL` of the frame
    (:func:`cover_distance`), and no farther than the one that keeps the dense part of the scan
    whole in frame (:func:`fit_distance`) from every side."""
    centre = site.centre
    el = math.radians(elevation_deg)
    dirs = _view_dirs(angles, elevation_deg)
    far = _far_distance(site, dirs, lens, aspect, fill)
    # one radius for the whole orbit (no breathing zoom): the closest the views need
    dist = float(cover_distance(site, centre, dirs, far, lens, aspect).min())
    return dist * math.cos(el), centre[2] + dist * math.sin(el)
