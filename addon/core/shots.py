"""Generated camera shots that fit any scan, and the clearance check of a path.

Pure numpy. A :class:`Site` summarises a scan for framing: its bounding box, a sample of its
points, its scanner stations and markers, and a hint of what it is (``aerial`` for airborne
LiDAR). The shot generators return ordinary :class:`~addon.core.camera_path.CameraPath`
objects in site coordinates, so they sample, render and save to JSON like the bundled paths:

* :func:`orbit` -- around the centre of the scan's dense part (:func:`dense_core`) at a raised
  angle, at the farthest distance from which the scan covers :data:`COVER_GOAL` of the frame
  (:func:`frame_coverage`, :func:`cover_distance`), never farther than the one that keeps it
  whole in frame (a one-station scan is orbited only over the side its scanner saw, a scan that
  does not read from every side over its best side, :func:`readable_side`);
* :func:`turntable` -- a full turn at a low angle around an object (the bunny), framed alike;
* :func:`walkthrough` -- from scanner station to scanner station at their height, looking
  where it goes (one station: a look round from it; none: a walk planned through the scan's
  free space at eye height, :func:`plan_free_path`);
* :func:`flyover` -- aerial and terrain data: a forward flight along the long side, looking
  down at the ground ahead;
* :func:`tracking` -- a long, thin scan (a scan line, a road, a pipeline): the camera travels
  along its dense part, framing a short stretch at a time.

:func:`auto_shot` picks one from the data (:func:`classify`). :func:`clearance` measures, per
frame, how close the camera comes to the scan; :func:`check_clearance` names the frames that
come closer than the near clip plus a margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import camera_path as cpath

SENSOR_WIDTH = 36.0                 # mm, Blender's default camera (sensor fit AUTO)
SHOTS = ("orbit", "turntable", "walkthrough", "flyover", "tracking")
AERIAL_SUFFIXES = (".las", ".laz")


@dataclass
class Site:
    """A scan summarised for framing, in site (common-frame) coordinates.

    points : (n, 3) float64, a sample of the scan's points (or vertices)
    lo, hi : (3,) float64, bounding box of all the scan's points
    stations : dict name -> (3,) float64 scanner origins that really are scanner positions
    markers : dict name -> (3,) float64
    hint : str or None, ``"aerial"`` for airborne data (LAS/LAZ)
    """

    points: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    stations: dict = field(default_factory=dict)
    markers: dict = field(default_factory=dict)
    hint: str | None = None

    @property
    def core(self) -> np.ndarray:
        """(m, 3) the dense part of the sample (:func:`dense_core`): what shots frame."""
        if getattr(self, "_core", None) is None:
            self._core = self.points[dense_core(self.points)]
        return self._core

    @property
    def footprints(self) -> np.ndarray:
        """(n, ) the surface each sampled point stands for, as the side of a square in metres
        (:func:`point_footprints`), for estimating how much of a frame the scan covers."""
        if getattr(self, "_footprints", None) is None:
            self._footprints = point_footprints(self.points)
        return self._footprints

    @property
    def normals(self) -> np.ndarray:
        """(n, 3) unit surface normal of each sampled point's voxel, zero where the points there
        do not lie on a surface (:func:`point_normals`)."""
        if getattr(self, "_normals", None) is None:
            self._normals = point_normals(self.points)
        return self._normals

    @property
    def centre(self) -> np.ndarray:
        """Where shots look: the middle of the 5th to 95th percentile of the dense part of the
        points on each axis (a scan's stray fragments do not pull the view off its subject)."""
        lo, hi = np.percentile(self.core, [5.0, 95.0], axis=0)
        return (lo + hi) / 2

    @property
    def size(self) -> np.ndarray:
        return np.asarray(self.hi) - np.asarray(self.lo)

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.size))

    def frame(self) -> cpath.SiteFrame:
        """The :class:`~addon.core.camera_path.SiteFrame` that resolves relative paths."""
        return cpath.SiteFrame(np.asarray(self.lo, np.float64), np.asarray(self.hi, np.float64),
                               dict(self.stations), dict(self.markers))


def make_site(points, stations=None, markers=None, hint=None, max_points: int = 200_000,
              seed: int = 0) -> Site:
    """A :class:`Site` from (n, 3) points; ``max_points`` of them (random) are kept.

    ``stations``: name -> origin, real scanner positions only (see :func:`real_station`).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    points = points[np.isfinite(points).all(1)]
    if len(points) == 0:
        raise ValueError("the scan has no points to frame")
    lo, hi = points.min(0), points.max(0)
    if len(points) > max_points:
        points = points[np.random.default_rng(seed).choice(len(points), max_points, replace=False)]
    kept = {str(name): np.asarray(o, np.float64) for name, o in (stations or {}).items()
            if np.isfinite(np.asarray(o, np.float64)).all()}
    return Site(points, lo, hi, kept, {str(k): np.asarray(v, np.float64) for k, v in (markers or {}).items()},
                hint)


STATION_SUFFIXES = (".ptx", ".e57")     # formats that store where the scanner stood


def real_station(source: str, origin) -> bool:
    """Whether a station's origin is where a scanner stood: PTX and E57 store it; the other
    readers (PLY, PTS, XYZ, LAS) give (0, 0, 0) when the file says nothing."""
    return str(source).lower().endswith(STATION_SUFFIXES) or bool(np.any(np.asarray(origin) != 0))


def site_from_scan_set(scan_set, hint=None, max_points: int = 200_000) -> Site:
    """A :class:`Site` from a :class:`~addon.core.scanset.ScanSet` (stations from its scans;
    ``aerial`` hint for LAS/LAZ sources)."""
    source = str(getattr(scan_set, "source", "") or "").lower()
    if hint is None and source.endswith(AERIAL_SUFFIXES):
        hint = "aerial"
    stations = {sc.name: sc.origin for sc in scan_set.scans if real_station(source, sc.origin)}
    return make_site(scan_set.positions, stations, None, hint, max_points)


# --------------------------------------------------------------------------- density

def _voxel_counts(points, voxel: float):
    """(n,) how many of ``points`` (n, 3) share each point's voxel of side ``voxel``."""
    keys = np.floor((points - points.min(0)) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    return counts[inverse.ravel()]


VOXELS_PER_AXIS = 40    # density voxels along the longest side of a scan (core, footprints, normals)


def voxel_side(lo, hi, per_axis: int = VOXELS_PER_AXIS) -> float:
    """The density voxel of a scan whose box is ``lo``..``hi`` (3,)."""
    return max(float(np.max(np.asarray(hi, np.float64) - np.asarray(lo, np.float64))) / per_axis, 1e-9)


def _voxel_side(points, per_axis: int = VOXELS_PER_AXIS) -> float:
    size = np.ptp(points, axis=0) if len(points) else np.zeros(3)
    # a hair over size / per_axis: the far face of the box falls in the last voxel, not in a
    # layer of its own that would hold a lone line of points
    return max(float(size.max()) * (1 + 1e-6) / per_axis, 1e-9)


def _voxel_components(keys) -> np.ndarray:
    """(v,) component label of each occupied voxel (v, 3) int64 keys, 26-connected."""
    dims = keys.max(0) + 3
    lin = ((keys[:, 0] + 1) * dims[1] + keys[:, 1] + 1) * dims[2] + keys[:, 2] + 1
    order = np.argsort(lin)
    lin_sorted = lin[order]
    label = np.arange(len(keys))
    pairs = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if (dx, dy, dz) <= (0, 0, 0):
                    continue            # each neighbour pair once
                q = lin + (dx * dims[1] + dy) * dims[2] + dz
                j = np.clip(np.searchsorted(lin_sorted, q), 0, len(lin) - 1)
                hit = lin_sorted[j] == q
                pairs.append(np.stack([np.flatnonzero(hit), order[j[hit]]], 1))
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), np.int64)
    # min-label propagation with pointer jumping until no label changes
    while True:
        lo = np.minimum(label[pairs[:, 0]], label[pairs[:, 1]])
        new = label.copy()
        np.minimum.at(new, pairs[:, 0], lo)
        np.minimum.at(new, pairs[:, 1], lo)
        new = new[new]
        if np.array_equal(new, label):
            return label
        label = new


def dense_core(points, per_axis: int = VOXELS_PER_AXIS, floor: float = 0.1, share: float = 0.2) -> np.ndarray:
    """(n,) bool: the points in the dense part of a scan, the subject that shots frame.

    The box is cut into voxels (``per_axis`` along its longest side). Kept are the points in
    connected groups of occupied voxels that hold at least ``share`` of the points (always the
    largest group), and of those the ones whose voxel holds at least ``floor`` times the typical
    (point-weighted median) voxel count. A scan's scattered fragments -- far ceiling patches seen
    at grazing angles, a second station's sliver 40 m away -- drop out, the subject stays.
    Never fewer than a third of the points.
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) < 8:
        return np.ones(len(points), bool)
    voxel = _voxel_side(points, per_axis)
    keys = np.floor((points - points.min(0)) / voxel).astype(np.int64)
    cells, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    comp = _voxel_components(cells)
    comp_points = np.bincount(comp, weights=counts, minlength=len(cells))
    big = (comp_points >= share * len(points)) | (comp_points == comp_points.max())
    per_point = counts[inverse]
    keep = big[comp[inverse]] & (per_point >= floor * np.median(per_point))
    if keep.sum() < len(points) / 3:
        keep = big[comp[inverse]]
    return keep


def point_footprints(points, per_axis: int = VOXELS_PER_AXIS, voxel: float | None = None) -> np.ndarray:
    """(n,) float64 the side (m) of the square of surface each point stands for.

    A scan samples surfaces: ``c`` points in a voxel of side ``v`` cover about ``v^2`` of
    surface, so each stands for a square of side ``v / sqrt(c)`` (a lone point: the whole
    voxel). What a mesh of the points, or their discs, fills in a frame is then the union of
    those squares seen from the camera. ``voxel``: the side to use (default: the box's longest
    side over ``per_axis``).
    """
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0)
    v = _voxel_side(points, per_axis) if voxel is None else float(voxel)
    return v / np.sqrt(_voxel_counts(points, v))


def point_normals(points, per_axis: int = VOXELS_PER_AXIS, flat: float = 0.1) -> np.ndarray:
    """(n, 3) float64 the normal of the plane through each point's voxel (the smallest axis of
    the voxel's point covariance), zero where fewer than 4 points share the voxel or they are
    not flat (smallest variance over ``flat`` times the middle one: a line, a blob)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.zeros_like(points)
    if len(points) < 4:
        return out
    v = _voxel_side(points, per_axis)
    keys = np.floor((points - points.min(0)) / v).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    rel = points - points.mean(0)
    mean = np.stack([np.bincount(inverse, rel[:, i]) for i in range(3)], 1) / counts[:, None]
    d = rel - mean[inverse]
    cov = np.empty((len(counts), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(inverse, d[:, i] * d[:, j]) / counts
    w, vec = np.linalg.eigh(cov)
    good = (counts >= 4) & (w[:, 0] <= flat * np.maximum(w[:, 1], 1e-30)) & (w[:, 1] > 0)
    normal = np.where(good[:, None], vec[:, :, 0], 0.0)
    return normal[inverse]


# --------------------------------------------------------------------------- framing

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


def _frames_for(seconds: float, fps: float) -> int:
    return max(2, int(round(seconds * fps)))


def _circle_path(name, centre, radius, height, angles, frames, lens, fps, target=None,
                 description=""):
    """Keys on a circle (angles in radians) looking at ``target``, at constant speed."""
    target = centre if target is None else target
    n = len(angles)
    key_frames = np.linspace(1, frames, n)
    keys = []
    for f, a in zip(key_frames, angles):
        loc = np.array([centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a), height])
        keys.append(cpath.Keyframe(frame=float(round(f, 3)), location=loc, look_at=np.asarray(target, float).copy()))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name=name, description=description, fps=fps,
                            frame_start=1, frame_end=int(frames), constant_speed=True, lens=lens)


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


def _seen_side(site: Site):
    """(azimuth, elevation) in degrees from the centre towards the scanner, when one station
    saw the scan from outside (its far side is empty); else None."""
    if len(site.stations) != 1:
        return None
    origin = next(iter(site.stations.values()))
    lo, hi = np.asarray(site.lo), np.asarray(site.hi)
    inside = ((origin >= lo) & (origin <= hi)).all()
    d = origin - site.centre
    if inside or np.linalg.norm(d[:2]) < 1e-9:
        return None
    return math.degrees(math.atan2(d[1], d[0])), math.degrees(math.atan2(d[2], np.linalg.norm(d[:2])))


def orbit(site: Site, seconds: float = 10.0, fps: float = 24.0, elevation: float | None = None,
          lens: float = 35.0, aspect: float = 16 / 9, fill: float = 0.9, arc: float | None = None
          ) -> cpath.CameraPath:
    """Orbit round the scan's centre, ``elevation`` degrees up, the whole scan in frame.

    Defaults: a full turn 25 degrees up; for a single-station scan seen from outside (its far
    side is empty) a 60-degree arc centred on the scanner's side, at about the scanner's own
    elevation (5 to 35 degrees), where the scan looks whole; for a scan that does not fill the
    frame from every side (:func:`readable_side`) a 90-degree arc over the side that does.
    The radius is the farthest at which the scan covers :data:`COVER_GOAL` of the frame.
    """
    side = _seen_side(site)
    if elevation is None:
        elevation = 25.0 if side is None else min(max(side[1], 5.0), 35.0)
    middle = side[0] if side is not None else None
    if arc is None:
        if side is None:
            middle = readable_side(site, elevation, lens, aspect, fill)
        arc = 360.0 if middle is None else (60.0 if side is not None else 90.0)
    start = math.radians(-90.0 if middle is None else middle) - (math.radians(arc) / 2 if middle is not None else 0.0)
    n_keys = max(5, int(math.ceil(arc / 30.0)) + 1)
    angles = start + np.linspace(0.0, math.radians(arc), n_keys)
    radius, height = _orbit_geometry(site, elevation, lens, aspect, fill, angles)
    return _circle_path("Orbit", site.centre, radius, height, angles, _frames_for(seconds, fps), lens,
                        fps, description=f"generated orbit, {arc:g} degrees at {elevation:g} degrees up")


def turntable(site: Site, seconds: float = 8.0, fps: float = 24.0, elevation: float = 12.0,
              lens: float = 50.0, aspect: float = 16 / 9, fill: float = 0.95) -> cpath.CameraPath:
    """One full turn round an object at a low angle, the object filling the frame; an object
    that does not read from every side (one range image of it, :func:`readable_side`) swings
    through the 90 degrees over the side that was scanned instead."""
    middle = readable_side(site, elevation, lens, aspect, fill)
    if middle is None:
        angles = math.radians(-90.0) + np.linspace(0.0, 2 * math.pi, 13)
        what = "one full turn"
    else:
        angles = math.radians(middle - 45.0) + np.linspace(0.0, math.pi / 2, 5)
        what = "a quarter turn over the scanned side"
    radius, height = _orbit_geometry(site, elevation, lens, aspect, fill, angles)
    return _circle_path("Turntable", site.centre, radius, height, angles, _frames_for(seconds, fps),
                        lens, fps, description=f"generated turntable, {what}")


def _station_tour(stations: dict, lo, hi) -> list:
    """Station names in walking order: greedy nearest neighbour from the one nearest an end of
    the box's long axis."""
    names = list(stations)
    pos = np.array([stations[n] for n in names])
    axis = int(np.argmax(np.asarray(hi) - np.asarray(lo)))
    order = [int(np.argmin(pos[:, axis]))]
    left = set(range(len(names))) - set(order)
    while left:
        last = pos[order[-1]]
        nxt = min(left, key=lambda j: float(np.linalg.norm(pos[j] - last)))
        order.append(nxt)
        left.remove(nxt)
    return [names[i] for i in order]


def walkthrough(site: Site, seconds: float | None = None, fps: float = 24.0, lens: float = 24.0,
                speed: float = 1.2) -> cpath.CameraPath:
    """Walk from scanner station to scanner station (the scanner stood in free space), looking
    ahead and a little down; one station: a slow look round from it; no stations: a walk
    through the scan's free space at eye height (:func:`plan_free_path`).

    ``speed``: metres per second along the stations when ``seconds`` is not given (the shot
    then lasts 6 to 20 s).
    """
    if not site.stations:
        return _free_walk(site, seconds, fps, lens, speed)
    diag = site.diagonal
    if len(site.stations) == 1:
        origin = next(iter(site.stations.values()))
        frames = _frames_for(seconds or 12.0, fps)
        r = max(0.15 * diag, 0.5)
        angles = np.linspace(0.0, 2 * math.pi, 9)
        keys = []
        for f, a in zip(np.linspace(1, frames, len(angles)), angles):
            target = origin + np.array([r * math.cos(a), r * math.sin(a), -0.1 * r])
            keys.append(cpath.Keyframe(frame=float(round(f, 3)), location=origin.copy(), look_at=target))
        keys[-1].frame = float(frames)
        return cpath.CameraPath(keyframes=keys, name="Look round", fps=fps, frame_start=1,
                                frame_end=frames, lens=lens,
                                description="generated look round from the scanner station")
    names = _station_tour(site.stations, site.lo, site.hi)
    pos = np.array([site.stations[n] for n in names], np.float64)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 1e-6])
    pos = pos[keep]
    if len(pos) < 2:
        site1 = Site(site.points, site.lo, site.hi, {names[0]: pos[0]}, site.markers, site.hint)
        return walkthrough(site1, seconds, fps, lens, speed)
    length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
    duration = seconds or min(max(length / speed, 6.0), 20.0)
    frames = _frames_for(duration, fps)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    key_frames = 1 + (frames - 1) * cum / cum[-1]
    ahead = max(0.1 * diag, 1.0)
    keys = []
    for i, p in enumerate(pos):
        d = pos[min(i + 1, len(pos) - 1)] - pos[max(i - 1, 0)]
        d[2] = 0.0
        if np.linalg.norm(d) < 1e-9:
            d = site.centre - p
            d[2] = 0.0
        d /= max(np.linalg.norm(d), 1e-12)
        target = p + ahead * d + np.array([0.0, 0.0, -0.15 * ahead])
        keys.append(cpath.Keyframe(frame=float(round(key_frames[i], 3)), location=p.copy(), look_at=target))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Walkthrough", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated walk along {len(pos)} scanner stations")


# --------------------------------------------------------------------------- tracking

LINE_ELONGATION = 6.0   # a scan whose dense part spreads this many times more along its principal
#                         axis than across it is a line (tracked): libptx's scan line 26.7, the
#                         other real samples 1.0-3.1 (Autzen 3.1, and aerial first anyway)
TRACK_STEP = 0.5        # m between tracking keys (at most TRACK_KEYS of them)
TRACK_KEYS = 40


def principal_axes(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre (3,), axes (3, 3) unit rows by decreasing spread, spreads (3,) standard
    deviations along them) of ``points`` (n, 3)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    centre = points.mean(0)
    rel = points - centre
    w, v = np.linalg.eigh(rel.T @ rel / max(len(points) - 1, 1))
    order = np.argsort(w)[::-1]
    return centre, v[:, order].T.copy(), np.sqrt(np.maximum(w[order], 0.0))


def is_line(site: Site, elongation: float = LINE_ELONGATION) -> bool:
    """Whether the dense part of the scan (:attr:`Site.core`) is long and thin -- a single scan
    line, a road, a pipeline, a corridor seen from outside: it spreads ``elongation`` times more
    along its principal axis than across it."""
    if len(site.core) < 8:
        return False
    spread = principal_axes(site.core)[2]
    return bool(spread[0] >= elongation * max(spread[1], 1e-12))


def _centreline(points, axis, centre, step: float, max_keys: int):
    """The middle of ``points`` (n, 3) along ``axis`` (3,): the median point of each stretch of
    about ``step`` metres between the 2nd and 98th percentile of the points' positions along
    the axis (empty stretches interpolated from their neighbours), lightly smoothed.

    Returns (centreline (k, 3), (k,) each stretch's middle position along the axis, (k,) how
    many points each stretch holds)."""
    t = (points - centre) @ axis
    a, b = np.percentile(t, [2.0, 98.0])
    length = float(b - a)
    n = int(min(max(round(length / step), 4), max_keys))
    edges = np.linspace(a, b, n + 1)
    mids = 0.5 * (edges[:-1] + edges[1:])
    which = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n - 1)
    inside = (t >= a) & (t <= b)
    line = np.full((n, 3), np.nan)
    counts = np.zeros(n, np.int64)
    for k in range(n):
        sel = points[inside & (which == k)]
        counts[k] = len(sel)
        if len(sel):
            line[k] = np.median(sel, axis=0)
    have = np.isfinite(line[:, 0])
    for c in range(3):
        line[:, c] = np.interp(mids, mids[have], line[have, c])
    smooth = line.copy()
    smooth[1:-1] = (line[:-2] + 2 * line[1:-1] + line[2:]) / 4     # ends fixed
    return smooth, mids, counts


def tracking(site: Site, seconds: float | None = None, fps: float = 24.0, lens: float = 85.0,
             aspect: float = 16 / 9, pitch: float = 70.0, speed: float = 1.0) -> cpath.CameraPath:
    """A tracking shot along a long, thin scan (:func:`is_line`): the camera travels beside
    and above its principal axis, ``pitch`` degrees down, framing a short stretch at a time.

    The shot follows the middle of the dense part of the scan (:func:`_centreline` of
    :attr:`Site.core`): a stray cluster tens of metres off the line is no part of the subject
    and would drag the framing into the void between them; along the line it keeps to the
    longest stretch whose points join up (a scan line's sparse far end is left out). The view looks across the line
    (from its side nearest straight down, so a line on a floor is seen from above, tilted
    ``90 - pitch`` degrees towards the scanner side, the line across the frame's width). One
    distance for the whole shot, the farthest from which every stretch covers
    :data:`COVER_GOAL` of the frame (:func:`cover_distance`), never closer to the scan than
    the clearance check allows (twice its limit, as :func:`cover_distance` keeps); a long
    ``lens`` keeps a thin line large in frame from there (libptx: a 12 cm band of discs seen
    from 1.1 m fills 38-48 % of an 85 mm frame, rendered at 64x36).
    ``speed``: metres per second along the line when ``seconds`` is not given (6 to 20 s).
    """
    core = site.core
    centre, axes, _ = principal_axes(core)
    axis = axes[0] * (1.0 if axes[0][int(np.argmax(np.abs(axes[0])))] > 0 else -1.0)
    diag = site.diagonal
    line, at, counts = _centreline(core, axis, centre, TRACK_STEP, TRACK_KEYS)
    # the dense stretch: where the points lie at most two thirds of the square of surface each
    # stands for apart (the film draws them as discs that size, :func:`point_footprints`), what
    # the scan shows joins up; a scan line thinning out to dots with gaps between them far from
    # its scanner (libptx: points 10-20 cm apart, 12 cm discs) is left out when the dense run
    # is at least a third of the line
    step = float(at[1] - at[0]) if len(at) > 1 else 1.0
    dense = counts * float(np.median(site.footprints)) >= 1.5 * step
    runs = np.flatnonzero(np.diff(np.concatenate([[0], dense.astype(np.int8), [0]])))
    if len(runs):
        starts, stops = runs[::2], runs[1::2]
        k = int(np.argmax(stops - starts))
        if stops[k] - starts[k] >= max(2, len(at) / 3):
            line, at = line[starts[k]:stops[k]], at[starts[k]:stops[k]]
    length = float(at[-1] - at[0])
    if length <= 0:
        raise ValueError("the scan has no length to track along")
    # the view: across the line, as near straight down as the line allows
    down = np.array([0.0, 0.0, -1.0])
    across = down - (down @ axis) * axis
    if np.linalg.norm(across) < 0.1:            # an upright line: look at it horizontally
        across = axes[1] - (axes[1] @ axis) * axis
        across[2] = 0.0
        if np.linalg.norm(across) < 1e-9:
            across = np.cross(axis, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    side = np.cross(axis, across)
    side /= np.linalg.norm(side)
    if site.stations:                           # lean towards where the scanner stood
        towards = np.mean([o for o in site.stations.values()], axis=0) - centre
        if towards @ side > 0:
            side = -side                        # the camera sits at -view from its target
    tilt = math.radians(90.0 - pitch)
    view = math.cos(tilt) * across + math.sin(tilt) * side
    # the stretch the frame spans at the start of the search: a tenth of the line (cover_distance
    # then comes closer until the scan fills enough of the frame)
    th = _tan_half_fov(lens, aspect)[0]
    far = max(0.1 * length, 1e-3) / (2 * th)
    dists = np.array([cover_distance(site, p, view[None], far, lens, aspect)[0] for p in line])
    # one distance (no breathing zoom), the closest the stretches need, backed off until no
    # key's camera comes closer to the scan than that search allowed (a kerb, a step in the
    # line rises towards the camera)
    limit = 2 * (near_clip(diag) + default_margin(diag))
    dist = float(dists.min())
    for _ in range(60):
        if _nearest(line - dist * view, site.points).min() >= limit:
            break
        dist *= 1.05
    # the ends: the frame stops where the line does, not half a frame past its last point
    half = 0.6 * dist * th
    ends = (at[0] + half, at[-1] - half) if at[-1] - at[0] > 4 * half else (at[0], at[-1])
    along = np.linspace(ends[0], ends[1], len(at))
    line = np.stack([np.interp(along, at, line[:, c]) for c in range(3)], 1)
    travel = float(along[-1] - along[0])
    frames = _frames_for(seconds or min(max(travel / speed, 6.0), 20.0), fps)
    key_frames = np.linspace(1.0, frames, len(line))
    keys = [cpath.Keyframe(frame=float(round(f, 3)), location=p - dist * view, look_at=p.copy())
            for f, p in zip(key_frames, line)]
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Tracking", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated tracking shot along {travel:.0f} m of the scan, "
                                        f"{dist:.2g} m from it")


# --------------------------------------------------------------------------- free space

EYE_HEIGHT = 1.6            # m above the floor, where a walkthrough without stations walks
FREE_CELLS = 64             # free-space grid cells along the longest horizontal side


@dataclass
class FreeSpace:
    """The walkable free space of an interior scan at eye height (a 2-D grid).

    origin : (2,) x, y of cell (0, 0)'s corner; cell : side (m)
    free : (nx, ny) bool, no scan point near eye height and a scanned floor below
    occupied : (nx, ny) bool, scan points near eye height (walls, furniture)
    clearance : (nx, ny) float64 m, distance from each cell centre to the nearest occupied
        cell at eye height (0 where not free)
    eye : float, the walking height (z)
    """

    origin: np.ndarray
    cell: float
    free: np.ndarray
    occupied: np.ndarray
    clearance: np.ndarray
    eye: float

    def centres(self, ij) -> np.ndarray:
        """(k, 3) world positions at eye height of cells ``ij`` (k, 2)."""
        ij = np.asarray(ij, np.float64).reshape(-1, 2)
        xy = self.origin + (ij + 0.5) * self.cell
        return np.column_stack([xy, np.full(len(xy), self.eye)])


def _grow(mask, r: int):
    """``mask`` (nx, ny) bool dilated (r > 0) or eroded (r < 0) by a square of |r| cells."""
    out = mask.copy()
    nx, ny = mask.shape
    for _ in range(abs(r)):
        pad = np.pad(out, 1, constant_values=r < 0)
        stack = [pad[1 + di:1 + di + nx, 1 + dj:1 + dj + ny] for di in (-1, 0, 1) for dj in (-1, 0, 1)]
        out = np.logical_or.reduce(stack) if r > 0 else np.logical_and.reduce(stack)
    return out


def free_space(site: Site, eye_height: float = EYE_HEIGHT, cells: int = FREE_CELLS) -> FreeSpace:
    """The free space of a scan at eye height, from an occupancy grid of its points.

    The floor is the 2nd percentile of the points' heights; the eye is ``eye_height`` over it
    (at most half the scan's height). A cell is occupied when a point lies within a band of one
    cell (at least 0.3 m) round the eye; it is free when it is not occupied and points lie below
    it (a scanned floor: outside the walls nothing was scanned). Clearance is the exact distance
    from each free cell to the nearest occupied one.
    """
    pts = site.points
    lo, hi = pts.min(0), pts.max(0)
    size = hi - lo
    cell = max(float(max(size[0], size[1])) / cells, 1e-6)
    floor = float(np.percentile(pts[:, 2], 2.0))
    eye = floor + min(eye_height, 0.5 * float(size[2]))
    band = max(cell, 0.3)
    nx, ny = (np.floor(size[:2] / cell).astype(int) + 1)
    ij = np.clip(np.floor((pts[:, :2] - lo[:2]) / cell).astype(np.int64), 0, [nx - 1, ny - 1])
    near_eye = np.abs(pts[:, 2] - eye) <= band
    below = pts[:, 2] < eye - band
    occupied = np.zeros((nx, ny), bool)
    occupied[ij[near_eye, 0], ij[near_eye, 1]] = True
    floor_seen = np.zeros((nx, ny), bool)
    floor_seen[ij[below, 0], ij[below, 1]] = True
    # a sparse scan leaves cells of its floor without a point: close those gaps (dilate, then
    # erode, by two cells) so they do not read as openings
    floor_seen = _grow(_grow(floor_seen, 2) | occupied, -2) | floor_seen
    free = floor_seen & ~occupied
    clearance = np.zeros((nx, ny))
    occ = np.argwhere(occupied)
    fr = np.argwhere(free)
    if len(occ) and len(fr):
        d = _nearest(fr.astype(np.float64), occ.astype(np.float64)) * cell
        clearance[fr[:, 0], fr[:, 1]] = d
    elif len(fr):
        clearance[fr[:, 0], fr[:, 1]] = float(max(size[0], size[1]))
    return FreeSpace(lo[:2].copy(), cell, free, occupied, clearance, eye)


def is_enclosed(site: Site, space: FreeSpace | None = None, rays: int = 16) -> bool:
    """Whether the scan surrounds its free space (an interior scanned without stations): from
    the most open free cell, at least three quarters of ``rays`` horizontal rays meet an
    occupied cell at eye height before they leave the scan's box, and points lie above it (a
    ceiling). An open scan -- a facade, a pump on a floor -- lets most rays out."""
    space = free_space(site) if space is None else space
    if not space.free.any():
        return False
    start = np.unravel_index(int(np.argmax(space.clearance)), space.free.shape)
    nx, ny = space.free.shape
    hits = 0
    for a in np.linspace(0.0, 2 * math.pi, rays, endpoint=False):
        step = np.array([math.cos(a), math.sin(a)]) * 0.5
        p = np.array(start, np.float64) + 0.5
        while True:
            p = p + step
            i, j = int(p[0]), int(p[1])
            if not (0 <= i < nx and 0 <= j < ny):
                break
            if space.occupied[i, j]:
                hits += 1       # a wall stops the ray (floorless gaps, a pit, are crossed)
                break
    centre = space.centres([start])[0]
    column = (np.abs(site.points[:, :2] - centre[:2]) <= max(2 * space.cell, 0.5)).all(1)
    ceiling = bool((site.points[column, 2] > space.eye + max(space.cell, 0.3)).any())
    return hits >= 0.75 * rays and ceiling


def _dijkstra(cost, start, mask):
    """Geodesic cost from ``start`` (i, j) over ``mask`` cells (8-connected; a step costs its
    length times the mean ``cost`` of its two cells). Returns (dist, previous flat index)."""
    import heapq

    nx, ny = mask.shape
    dist = np.full(nx * ny, np.inf)
    prev = np.full(nx * ny, -1, np.int64)
    flat_cost = cost.ravel()
    free = mask.ravel()
    s = start[0] * ny + start[1]
    dist[s] = 0.0
    heap = [(0.0, s)]
    steps = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    while heap:
        d, k = heapq.heappop(heap)
        if d > dist[k]:
            continue
        i, j = divmod(k, ny)
        for di, dj, length in steps:
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny:
                q = a * ny + b
                if free[q]:
                    nd = d + length * 0.5 * (flat_cost[k] + flat_cost[q])
                    if nd < dist[q]:
                        dist[q], prev[q] = nd, k
                        heapq.heappush(heap, (nd, q))
    return dist.reshape(nx, ny), prev


def plan_free_path(site: Site, space: FreeSpace | None = None, min_clearance: float | None = None
                   ) -> np.ndarray:
    """(k, 3) a walk through the scan's free space at eye height, between two far-apart free
    cells, along the ridge of the free space (as far from the walls as the room allows).

    Cells with at least ``min_clearance`` (default: twice the clearance check's limit, at least
    0.4 m) are walkable; the largest connected walkable region is used. The two ends are the
    region's geodesic extremes (from its most open cell, the farthest cell, then the farthest
    from that); the route between them is the cheapest path where a step costs more the nearer
    it runs to a wall (1 / clearance), which keeps it on the ridge. Raises ValueError when the
    scan has no walkable free space.
    """
    space = free_space(site) if space is None else space
    if min_clearance is None:
        diag = site.diagonal
        min_clearance = max(2 * (near_clip(diag) + default_margin(diag)), 0.4)
    walk = space.free & (space.clearance >= min_clearance)
    if walk.sum() < 2:
        raise ValueError("the scan has no free space wide enough to walk through")
    cost = 1.0 / np.maximum(space.clearance, 1e-6)
    seed = np.unravel_index(int(np.argmax(np.where(walk, space.clearance, -1.0))), walk.shape)
    d0, _ = _dijkstra(np.ones_like(cost), seed, walk)
    region = np.isfinite(d0)                # the walkable cells connected to the most open one
    a = np.unravel_index(int(np.argmax(np.where(region, d0, -1.0))), walk.shape)
    da, _ = _dijkstra(np.ones_like(cost), a, region)
    b = np.unravel_index(int(np.argmax(np.where(region, da, -1.0))), walk.shape)
    _, prev = _dijkstra(cost, a, region)
    ny = walk.shape[1]
    k, route = b[0] * ny + b[1], []
    while k >= 0:
        route.append(divmod(int(k), ny))
        k = prev[k]
    route = np.array(route[::-1], np.float64)
    if len(route) < 2:
        raise ValueError("the scan's free space is a single spot; nowhere to walk")
    # smooth the staircase of cells (moving average, ends fixed), then keep the clearance:
    # a smoothed point that left the walkable cells goes back to its cell's centre
    pts = route.copy()
    w = 3
    for _ in range(2):
        sm = pts.copy()
        for i in range(1, len(pts) - 1):
            sm[i] = pts[max(0, i - w):i + w + 1].mean(0)
        pts = sm
    cells = np.clip(np.floor(pts).astype(int), 0, np.array(walk.shape) - 1)
    off = ~region[cells[:, 0], cells[:, 1]]
    pts[off] = route[off]
    return space.centres(pts)


def _free_walk(site: Site, seconds: float | None, fps: float, lens: float, speed: float,
               route: np.ndarray | None = None) -> cpath.CameraPath:
    """A walkthrough along :func:`plan_free_path`, looking ahead along the route."""
    route = plan_free_path(site) if route is None else route
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    if length <= 0:
        raise ValueError("the scan's free space is a single spot; nowhere to walk")
    # keys about every 1.5 m of route (at least 4), evenly spaced along it
    n_keys = int(min(max(4, round(length / 1.5) + 1), 40))
    at = np.linspace(0.0, length, n_keys)
    keys_loc = np.stack([np.interp(at, cum, route[:, i]) for i in range(3)], 1)
    duration = seconds or min(max(length / speed, 6.0), 20.0)
    frames = _frames_for(duration, fps)
    ahead = max(1.5, 0.05 * site.diagonal)
    keys = []
    for i, p in enumerate(keys_loc):
        # look where the walk will be a little later (along the route, not across a corner)
        u = min(at[i] + ahead, length)
        target = np.array([np.interp(u, cum, route[:, c]) for c in range(3)])
        if np.linalg.norm(target[:2] - p[:2]) < 1e-6:      # the end: keep the last heading
            target = p + (p - keys_loc[i - 1])
        target[2] = p[2] - 0.15 * ahead
        keys.append(cpath.Keyframe(frame=float(round(1 + (frames - 1) * at[i] / length, 3)),
                                   location=p.copy(), look_at=target))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Walkthrough", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated walk of {length:.0f} m through the free space")


def flyover(site: Site, seconds: float = 12.0, fps: float = 24.0, lens: float = 30.0,
            pitch: float = 40.0) -> cpath.CameraPath:
    """A forward flight along the long side of aerial or terrain data, ``pitch`` degrees down,
    high enough above the highest point, with the ground filling the frame."""
    lo, hi = np.asarray(site.lo, np.float64), np.asarray(site.hi, np.float64)
    size = hi - lo
    long_axis = 0 if size[0] >= size[1] else 1
    short_axis = 1 - long_axis
    ground = float(np.median(site.points[:, 2]))
    height = max(0.3 * size[short_axis], 1.5 * (hi[2] - ground), 0.05 * site.diagonal)
    look = height / math.tan(math.radians(pitch))           # ground distance to the target
    # the frame's top edge hits the ground this far ahead: keep it on the terrain
    top = math.radians(pitch) - math.atan(_tan_half_fov(lens, 16 / 9)[1])
    reach = height / math.tan(max(top, math.radians(5.0)))
    a = lo[long_axis] + 0.1 * size[long_axis]
    b = max(hi[long_axis] - 0.1 * size[long_axis] - reach, a + 0.2 * size[long_axis])
    n = 5
    t = np.linspace(0.0, 1.0, n)
    frames = _frames_for(seconds, fps)
    keys = []
    for i, u in enumerate(t):
        loc = np.empty(3)
        loc[long_axis] = a + u * (b - a)
        # a gentle S across the short side, as a pilot would fly it
        loc[short_axis] = lo[short_axis] + size[short_axis] * (0.5 + 0.12 * math.sin(2 * math.pi * u))
        loc[2] = ground + height
        target = loc.copy()
        target[long_axis] += look
        target[2] = ground
        keys.append(cpath.Keyframe(frame=float(round(1 + u * (frames - 1), 3)), location=loc, look_at=target))
    keys[-1].frame = float(frames)
    return cpath.CameraPath(keyframes=keys, name="Flyover", fps=fps, frame_start=1, frame_end=frames,
                            constant_speed=True, lens=lens,
                            description=f"generated flyover {height:.0f} m above the ground")


# --------------------------------------------------------------------------- choice

def classify(site: Site) -> str:
    """What kind of scan this is: ``aerial``, ``interior``, ``object``, ``line`` or ``site``.

    aerial: the hint says so (LAS/LAZ), or the box is much wider than high and over 100 m;
    interior: a scanner station stands inside the box (scanned from within), or, without
    stations, the scan surrounds free space at eye height (:func:`is_enclosed`);
    object: at most 3 m across; line: the dense part is long and thin (:func:`is_line`: a scan
    line, a road, a pipeline), tracked; site: anything else (orbited).
    """
    size = site.size
    horizontal = float(max(size[0], size[1]))
    if site.hint == "aerial" or (horizontal > 100.0 and size[2] < 0.3 * horizontal):
        return "aerial"
    lo, hi = np.asarray(site.lo), np.asarray(site.hi)
    inside = [o for o in site.stations.values() if ((o >= lo) & (o <= hi)).all()]
    if inside:
        return "interior"
    if float(size.max()) <= 3.0:
        return "object"
    if not site.stations and is_enclosed(site):
        return "interior"
    if is_line(site):
        return "line"
    return "site"


def auto_shot(site: Site, fps: float = 24.0) -> cpath.CameraPath:
    """The generated shot that suits the data (see :func:`classify`)."""
    kind = classify(site)
    if kind == "aerial":
        return flyover(site, fps=fps)
    if kind == "interior":
        return walkthrough(site, fps=fps)
    if kind == "object":
        return turntable(site, fps=fps)
    if kind == "line":
        return tracking(site, fps=fps)
    return orbit(site, fps=fps)


def make_shot(kind: str, site: Site, fps: float = 24.0) -> cpath.CameraPath:
    """``auto`` or one of :data:`SHOTS`."""
    if kind == "auto":
        return auto_shot(site, fps)
    if kind not in SHOTS:
        raise ValueError(f"unknown shot {kind!r}; use auto or one of {', '.join(SHOTS)}")
    return {"orbit": orbit, "turntable": turntable, "walkthrough": walkthrough,
            "flyover": flyover, "tracking": tracking}[kind](site, fps=fps)


# --------------------------------------------------------------------------- clearance

def near_clip(diagonal: float) -> float:
    """The film camera's near clip for a scene of this size (what the film sets)."""
    return max(0.01, diagonal * 1e-4)


def default_margin(diagonal: float) -> float:
    """Extra room beyond the near clip: 1 % of the scan's diagonal, at least 1 cm."""
    return max(0.01, 0.01 * diagonal)


def _nearest(locations, points, chunk: int = 4_000_000) -> np.ndarray:
    """Exact nearest distances by brute force, in chunks that bound the memory."""
    out = np.full(len(locations), np.inf)
    if len(points) == 0:
        return out
    per = max(1, chunk // len(points))
    for i in range(0, len(locations), per):
        q = locations[i:i + per]
        d2 = ((q[:, None, :] - points[None, :, :]) ** 2).sum(-1)
        out[i:i + per] = np.sqrt(d2.min(1))
    return out


def clearance(locations, points, exact_below: float | None = None, n_sample: int = 20_000,
              seed: int = 0) -> np.ndarray:
    """(k,) distance from each camera location (k, 3) to the nearest of ``points`` (n, 3).

    A random sample of ``n_sample`` points gives an upper bound per frame; frames whose bound is
    under ``3 * exact_below`` (all frames when it is None) are then measured against every
    point within their bound, so every distance below ``exact_below`` is exact.
    """
    locations = np.asarray(locations, np.float64).reshape(-1, 3)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) <= n_sample:
        return _nearest(locations, points)
    sample = points[np.random.default_rng(seed).choice(len(points), n_sample, replace=False)]
    bound = _nearest(locations, sample)
    redo = np.arange(len(locations)) if exact_below is None else np.flatnonzero(bound < 3 * exact_below)
    for i in redo:
        near = points[(np.abs(points - locations[i]) <= bound[i]).all(1)]
        if len(near):
            bound[i] = min(bound[i], float(np.sqrt(((near - locations[i]) ** 2).sum(1)).min()))
    return bound


@dataclass
class ClearanceReport:
    """Frames whose camera comes closer to the scan than ``limit`` metres."""

    frames: np.ndarray          # (k,) every sampled frame
    distances: np.ndarray       # (k,) m
    limit: float

    @property
    def too_close(self) -> np.ndarray:
        return self.frames[self.distances < self.limit]

    @property
    def ok(self) -> bool:
        return len(self.too_close) == 0

    def message(self, name: str = "camera path") -> str:
        bad = self.too_close
        if not len(bad):
            return f"{name}: the camera keeps at least {self.limit:.3g} m from the scan"
        return (f"{name}: the camera comes closer than {self.limit:.3g} m (near clip + margin) to the "
                f"scan at {len(bad)} frame(s): {_ranges(bad)} (closest {self.distances.min():.3g} m)")


def _ranges(frames) -> str:
    frames = [int(f) for f in frames]
    out, start = [], frames[0]
    for a, b in zip(frames, frames[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out)


def check_clearance(path: cpath.CameraPath, site: Site, near: float | None = None,
                    margin: float | None = None) -> ClearanceReport:
    """Sample ``path`` (resolved against ``site`` when relative) and measure its clearance."""
    if not path.is_resolved:
        path = cpath.resolve_path(path, site.frame())
    samples = cpath.sample_path(path)
    diag = site.diagonal
    limit = (near_clip(diag) if near is None else near) + (default_margin(diag) if margin is None else margin)
    return ClearanceReport(np.asarray(samples.frames),
                           clearance(samples.locations, site.points, exact_below=limit), limit)
