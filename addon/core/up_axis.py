"""Which way is up: turning a scan set whose files are Y-up (or X-up) into Blender's Z-up.

Terrestrial scanners level themselves, so their files are Z-up like Blender. Object scans are
often not: the Stanford range scans (``bun.conf``) and most meshes from photogrammetry put Y
up, so a film of them orbits an object lying on its side. Blender's own importers take an
"Up Axis" option for this; :func:`rotate_up` is ours, and :func:`turntable_up_axis` guesses
it from the stations when they turn about one axis, as the scans of an object on a turntable
(or a scanner moved round it) do. A mesh has no stations: :func:`resting_up_axis` guesses the
side a compact object stands on (the Stanford bunny's flat base).
"""

from __future__ import annotations

import numpy as np

from .rotation import matrix_to_rotation_vector
from .scanset import Scan, ScanSet

#: the file axis that points up, as Blender's importers name them
UP_AXES = ("Z", "Y", "X", "-Z", "-Y", "-X")

# Proper rotations (column vectors) that take each file axis to +Z, by the shortest turn
_TO_Z = {
    "Z": np.eye(3),
    "Y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),       # +90 deg about X
    "-Y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),      # -90 deg about X
    "X": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),       # -90 deg about Y
    "-X": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),      # +90 deg about Y
    "-Z": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),     # 180 deg about X
}

#: files that hold objects as often as sites, whose up axis a resting guess may tell; the
#: terrestrial (PTX, E57, PTS) and airborne (LAS/LAZ) formats come from levelled, Z-up scanners
OBJECT_SUFFIXES = (".ply", ".xyz", ".txt", ".csv", ".obj", ".stl")
#: a station turned by less than this (degrees) says nothing about the turntable's axis
MIN_TURN_DEG = 10.0
#: how close (degrees) a station's turn axis must lie to a file axis to count for it
AXIS_TOLERANCE_DEG = 20.0


def up_rotation(axis: str) -> np.ndarray:
    """(3, 3) rotation taking the file axis ``axis`` (one of :data:`UP_AXES`) to +Z."""
    key = str(axis).upper()
    if key not in _TO_Z:
        raise ValueError(f"up axis must be one of {', '.join(UP_AXES)} (or 'auto'), got {axis!r}")
    return _TO_Z[key].copy()


def turntable_up_axis(scans: list[Scan]) -> str:
    """The file axis the stations turn about ("Z", "Y" or "X"), "Z" when they do not say.

    Each station's rotation relative to the first is a turn about some axis. When most of the
    stations that turned by more than :data:`MIN_TURN_DEG` turned about one file axis (within
    :data:`AXIS_TOLERANCE_DEG`), and at least two did, that axis is up: a turntable, or a
    levelled scanner moved round a site (Z). The sign cannot be told from a turn, so a Y or X
    axis is taken as positive, the convention of Y-up files. Single stations and scattered
    turns give "Z", Blender's own up.
    """
    if len(scans) < 3:
        return "Z"
    first = np.asarray(scans[0].pose, np.float64)[:3, :3]
    votes = {"X": 0, "Y": 0, "Z": 0}
    turned = 0
    cos_tol = np.cos(np.radians(AXIS_TOLERANCE_DEG))
    for scan in scans[1:]:
        relative = np.asarray(scan.pose, np.float64)[:3, :3] @ first.T
        vector = matrix_to_rotation_vector(relative)
        angle = float(np.linalg.norm(vector))
        if np.degrees(angle) < MIN_TURN_DEG:
            continue
        turned += 1
        direction = np.abs(vector / angle)
        best = int(np.argmax(direction))
        if direction[best] >= cos_tol:
            votes["XYZ"[best]] += 1
    axis, count = max(votes.items(), key=lambda kv: (kv[1], kv[0] == "Z"))
    if count >= 2 and 2 * count > turned:
        return axis
    return "Z"


def rotate_up(scan_set: ScanSet, axis: str) -> ScanSet:
    """``scan_set`` turned so that the file axis ``axis`` points up (+Z); "auto" asks
    :func:`turntable_up_axis`, and where the stations say nothing, for the files objects come in
    (:data:`OBJECT_SUFFIXES`: a single Stanford range scan, a point list), :func:`resting_up_axis`.
    "Z" returns it unchanged.

    Positions, normals, every station's pose and origin turn together, so the scanner
    directions the meshing and fusion rely on still hold; ``metadata["up_axis"]`` records the
    file axis that was up. Range grids and attributes are per point and need nothing.
    """
    if str(axis).lower() == "auto":
        axis = turntable_up_axis(scan_set.scans)
        if axis == "Z" and str(scan_set.source or "").lower().endswith(OBJECT_SUFFIXES):
            axis = resting_up_axis(scan_set.positions)
    rotation = up_rotation(axis)
    if str(axis).upper() == "Z":
        return scan_set
    pose_turn = np.eye(4)
    pose_turn[:3, :3] = rotation
    scans = [Scan(s.name, pose_turn @ np.asarray(s.pose, np.float64), rotation @ np.asarray(s.origin, np.float64),
                  s.start, s.stop, s.grid_shape, s.grid_index) for s in scan_set.scans]
    normals = None if scan_set.normals is None else \
        (np.asarray(scan_set.normals) @ rotation.T).astype(scan_set.normals.dtype)
    metadata = dict(scan_set.metadata)
    metadata["up_axis"] = str(axis).upper()
    return ScanSet(scan_set.positions @ rotation.T, scan_set.colors, scan_set.intensity, normals,
                   scans, scan_set.source, metadata, scan_set.triangles,
                   dict(scan_set.point_attributes))


#: the slab at an object's bottom, as a share of its height, whose points are its base
RESTING_SLAB = 0.02
#: an object whose longest extent is more than this times its shortest (a terrain tile, a
#: facade, a corridor) is not taken for one standing on a base: it keeps Z
COMPACT_RATIO = 3.0
#: least share of an object's footprint its base must cover to count as one it stands on
MIN_BASE_SHARE = 0.15


def _hull_area(xy: np.ndarray) -> float:
    """Area of the 2D convex hull of (k, 2) points (Andrew's monotone chain)."""
    pts = np.unique(np.round(np.asarray(xy, np.float64), 12), axis=0)
    if len(pts) < 3:
        return 0.0
    hull = []
    for sweep in (pts, pts[::-1]):
        chain = []
        for p in sweep:
            while len(chain) >= 2 and ((chain[-1][0] - chain[-2][0]) * (p[1] - chain[-2][1])
                                       - (chain[-1][1] - chain[-2][1]) * (p[0] - chain[-2][0])) <= 0:
                chain.pop()
            chain.append(p)
        hull.extend(chain[:-1])
    h = np.array(hull)
    return 0.5 * abs(float(np.dot(h[:, 0], np.roll(h[:, 1], -1)) - np.dot(h[:, 1], np.roll(h[:, 0], -1))))


def _inside_hull(xy: np.ndarray, point) -> bool:
    """Whether ``point`` (2,) lies in the convex hull of (k, 2) points (the hull's area does not
    grow when it is added)."""
    area = _hull_area(xy)
    return area > 0 and _hull_area(np.vstack([xy, np.asarray(point, np.float64)[None]])) <= area * (1 + 1e-9)


def resting_up_axis(points: np.ndarray, max_points: int = 20_000) -> str:
    """The file axis that points up for a compact object resting on its flattest base, "Z" when
    nothing says otherwise.

    For each of the six axes as up, the object's base is its points in the bottom
    :data:`RESTING_SLAB` of its height; the side it stands on is the one whose base covers the
    largest share of its footprint (both as convex hulls seen from above) with the centre of its
    points above the base, so it would not tip over. Z stays unless that side's base covers at
    least :data:`MIN_BASE_SHARE` of the footprint and twice Z's share: a room's floor is as
    large as its walls, so a room keeps Z. Objects that are not compact
    (:data:`COMPACT_RATIO`) keep Z.

    points : (n, 3) the object's vertices (a random ``max_points`` of them are used).
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    if len(pts) < 10:
        return "Z"
    extent = np.ptp(pts, axis=0)
    if extent.min() <= 0 or extent.max() > COMPACT_RATIO * extent.min():
        return "Z"
    centre = pts.mean(axis=0)
    shares = {}
    for axis in UP_AXES:
        rotation = _TO_Z[axis]
        turned = pts @ rotation.T
        height = turned[:, 2]
        base = turned[height <= height.min() + RESTING_SLAB * np.ptp(height), :2]
        footprint = _hull_area(turned[:, :2])
        stands = _inside_hull(base, (rotation @ centre)[:2])
        shares[axis] = _hull_area(base) / footprint if stands and footprint > 0 else 0.0
    best = max(shares, key=shares.get)
    if best == "Z" or shares[best] < MIN_BASE_SHARE or shares["Z"] * 2 > shares[best]:
        return "Z"
    return best
