"""Scan set: the registered points of one or more scanner stations, as flat arrays.

Readers in ``addon.formats`` fill a :class:`ScanSet`; meshing, export and the Blender
bridge consume it. All point arrays are aligned: row ``i`` of ``positions``, ``colors``,
``intensity`` and ``normals`` describe the same point. Each :class:`Scan` (station) owns the
contiguous slice ``start:stop`` of those arrays.

Frames: ``positions`` are in the common (registered) frame. ``Scan.pose`` maps the
station's local scanner frame into it, with column vectors::

    p_common = pose[:3, :3] @ p_local + pose[:3, 3]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Scan:
    """One scanner station inside a :class:`ScanSet`.

    Attributes
    ----------
    name : str
        Station name (from the file, or ``"<file stem>_<k>"``).
    pose : (4, 4) float64
        Local scanner frame -> common frame (column-vector convention, last row 0 0 0 1).
    origin : (3,) float64
        Scanner position in the common frame (``pose[:3, 3]`` unless the file says otherwise).
    start, stop : int
        The slice of the scan set's point arrays that this station owns.
    grid_shape : (rows, columns) or None
        Size of the range image for structured scans; None for unstructured ones.
    grid_index : (stop - start,) int64 or None
        Flat grid cell ``row * columns + column`` of each point; None when unstructured.
        Row 0 is the first row as stored in the file (for PTX and E57, the lowest elevation).
    """

    name: str
    pose: np.ndarray
    origin: np.ndarray
    start: int
    stop: int
    grid_shape: tuple[int, int] | None = None
    grid_index: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        return self.stop - self.start

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


@dataclass
class ScanSet:
    """Points of one or more stations in a common frame.

    Attributes
    ----------
    positions : (n, 3) float64
        Registered point coordinates, in file units (metres for scanners; LAS may be feet).
    colors : (n, 3) uint8 or None
        sRGB colour per point.
    intensity : (n,) float32 or None
        Return intensity scaled to 0..1.
    normals : (n, 3) float32 or None
        Unit normals when the file has them.
    scans : list of Scan
        Stations, covering ``positions`` in order without gaps.
    source : str
        Path of the file that was read (for messages and custom properties).
    metadata : dict
        Format-specific extras that are worth keeping (units, CRS text, header fields).
    triangles : (m, 3) int32 or None
        Faces when the file is a mesh (a PLY with a ``face`` element), indices into ``positions``.
    point_attributes : dict[str, (n,) ndarray]
        Other per-point values worth keeping as attributes (LAS ``classification``,
        ``return_number``), aligned with ``positions``.
    """

    positions: np.ndarray
    colors: np.ndarray | None = None
    intensity: np.ndarray | None = None
    normals: np.ndarray | None = None
    scans: list[Scan] = field(default_factory=list)
    source: str = ""
    metadata: dict = field(default_factory=dict)
    triangles: np.ndarray | None = None
    point_attributes: dict = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(len(self.positions))

    def validate(self) -> None:
        """Raise ValueError if the arrays or station slices are inconsistent."""
        n = self.n_points
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise ValueError(f"{self.source}: positions must be (n, 3), got {self.positions.shape}")
        for name in ("colors", "intensity", "normals"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"{self.source}: {name} has {len(values)} rows for {n} points")
        for name, values in self.point_attributes.items():
            if len(values) != n:
                raise ValueError(f"{self.source}: attribute {name!r} has {len(values)} rows for "
                                 f"{n} points")
        if self.triangles is not None:
            t = self.triangles
            if t.ndim != 2 or t.shape[1] != 3:
                raise ValueError(f"{self.source}: triangles must be (m, 3), got {t.shape}")
            if len(t) and (t.min() < 0 or t.max() >= n):
                raise ValueError(f"{self.source}: a face refers to a vertex that does not exist")
        cursor = 0
        for scan in self.scans:
            if scan.start != cursor or scan.stop < scan.start:
                raise ValueError(f"{self.source}: station {scan.name!r} slice {scan.start}:{scan.stop} "
                                 f"does not follow the previous one (expected start {cursor})")
            if scan.grid_index is not None and len(scan.grid_index) != scan.n_points:
                raise ValueError(f"{self.source}: station {scan.name!r} grid_index length mismatch")
            cursor = scan.stop
        if self.scans and cursor != n:
            raise ValueError(f"{self.source}: stations cover {cursor} of {n} points")

    def subset(self, keep: np.ndarray) -> "ScanSet":
        """A new scan set with only the points where ``keep`` (n,) bool is True, stations kept.

        Faces keep only the triangles whose three corners all stay, renumbered.
        """
        keep = np.asarray(keep, dtype=bool)
        scans = []
        cursor = 0
        for scan in self.scans:
            local_keep = keep[scan.start:scan.stop]
            count = int(local_keep.sum())
            grid_index = None if scan.grid_index is None else scan.grid_index[local_keep]
            scans.append(Scan(scan.name, scan.pose, scan.origin, cursor, cursor + count,
                              scan.grid_shape, grid_index))
            cursor += count
        pick = lambda a: None if a is None else a[keep]  # noqa: E731
        triangles = None
        if self.triangles is not None:
            new_index = np.cumsum(keep, dtype=np.int64) - 1
            whole = keep[self.triangles].all(axis=1)
            triangles = new_index[self.triangles[whole]].astype(np.int32)
        return ScanSet(self.positions[keep], pick(self.colors), pick(self.intensity),
                       pick(self.normals), scans, self.source, dict(self.metadata), triangles,
                       {k: v[keep] for k, v in self.point_attributes.items()})


def concatenate(scan_sets: list[ScanSet], source: str = "") -> ScanSet:
    """Join several scan sets (e.g. the files of a Stanford ``.conf``) into one.

    Colour, intensity, normals, faces and each point attribute survive only if every part has them.
    """
    if not scan_sets:
        raise ValueError("concatenate needs at least one scan set")
    positions = np.concatenate([s.positions for s in scan_sets])

    def join(name):
        parts = [getattr(s, name) for s in scan_sets]
        return None if any(p is None for p in parts) else np.concatenate(parts)

    scans = []
    offset = 0
    for part in scan_sets:
        for scan in part.scans:
            scans.append(Scan(scan.name, scan.pose, scan.origin, scan.start + offset,
                              scan.stop + offset, scan.grid_shape, scan.grid_index))
        offset += part.n_points
    triangles = None
    if all(s.triangles is not None for s in scan_sets):
        starts = np.cumsum([0] + [s.n_points for s in scan_sets[:-1]])
        triangles = np.concatenate([s.triangles + np.int32(k) for s, k in zip(scan_sets, starts)])
    names = set.intersection(*(set(s.point_attributes) for s in scan_sets))
    attributes = {k: np.concatenate([s.point_attributes[k] for s in scan_sets]) for k in sorted(names)}
    return ScanSet(positions, join("colors"), join("intensity"), join("normals"), scans,
                   source or scan_sets[0].source, {}, triangles, attributes)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) pose to (n, 3) points (column-vector convention). Returns (n, 3) float64."""
    pose = np.asarray(pose, dtype=np.float64)
    return points @ pose[:3, :3].T + pose[:3, 3]
