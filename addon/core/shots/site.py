"""A scan summarised for framing (:class:`Site`): its box, a sample of its points, its
scanner stations and markers, and a hint of what it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import camera_path as cpath
from .density import dense_core, point_footprints, point_normals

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
