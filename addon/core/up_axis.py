"""Which way is up: turning a scan set whose files are Y-up (or X-up) into Blender's Z-up.

Terrestrial scanners level themselves, so their files are Z-up like Blender. Object scans are
often not: the Stanford range scans (``bun.conf``) and most meshes from photogrammetry put Y
up, so a film of them orbits an object lying on its side. Blender's own importers take an
"Up Axis" option for this; :func:`rotate_up` is ours, and :func:`turntable_up_axis` guesses
it from the stations when they turn about one axis, as the scans of an object on a turntable
(or a scanner moved round it) do.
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
    :func:`turntable_up_axis`. "Z" returns it unchanged.

    Positions, normals, every station's pose and origin turn together, so the scanner
    directions the meshing and fusion rely on still hold; ``metadata["up_axis"]`` records the
    file axis that was up. Range grids and attributes are per point and need nothing.
    """
    if str(axis).lower() == "auto":
        axis = turntable_up_axis(scan_set.scans)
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
