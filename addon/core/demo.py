"""The demo site: the procedural theatre scanned from two stations, in memory.

This is the default data of the tests, benchmarks and the README's main command (the seed
paper's Östgöta theatre scans are not available). :func:`simulate_demo` scans
:func:`addon.core.theatre.build_theatre` from :data:`DEFAULT_STATIONS`; the noise-free ground
truth is :func:`ground_truth` (rebuilt in well under a second, deterministic) and
:func:`score_mesh` measures a reconstruction against it. Nothing here touches files: the cached
PTX/E57 demo scan and the ground-truth PLY are written by :mod:`addon.formats.demo_scan`.

The two stations stand in the central aisle of the stalls, 1.6 m up, each turned a little about
z so that registration is not trivially the identity; all six marker spheres
(:data:`MARKER_CENTRES`) are visible from both.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import theatre
from .scanner import ScannerSettings, Simulation, Station, simulate_scans, step_for_points

#: Bump when the theatre, the scanner model or the file layout changes, to invalidate caches.
DEMO_VERSION = 1
DEFAULT_N_POINTS = 300_000
DEFAULT_SEED = 2007
DEFAULT_STATIONS = (
    Station("stalls_front", (-0.3, 10.5, 1.6), 12.0),
    Station("stalls_rear", (0.4, 20.0, 1.6), -7.0),
)
MARKER_CENTRES = theatre.MARKER_CENTRES
MARKER_RADIUS = theatre.MARKER_RADIUS


def ground_truth(cell: float = 0.5) -> theatre.Theatre:
    """The ground-truth theatre mesh (positions, triangles, material ids, markers)."""
    return theatre.build_theatre(cell)


def clearance(points, site: theatre.Theatre | None = None) -> np.ndarray:
    """Distance (m) from each of ``points`` (k, 3) to the nearest theatre surface.

    For placing cameras and lights: a camera path is safe where this stays above the near clip
    distance. ``site`` defaults to :func:`ground_truth`.
    """
    from .distance import point_distances

    site = site or ground_truth()
    return point_distances(points, site.positions, site.triangles)


def score_mesh(positions, triangles, offset=(0.0, 0.0, 0.0), site: theatre.Theatre | None = None,
               **options):
    """Accuracy of a mesh reconstructed from the demo scan against the theatre, in millimetres.

    Parameters
    ----------
    positions : (n, 3) float
        Reconstructed vertices; ``offset`` (3,) is added first (a Blender object's
        ``scanreel_offset``).
    triangles : (m, 3) int
        May be empty to score the points alone.
    **options
        Passed to :func:`addon.core.accuracy.mesh_accuracy` (``n_surface_samples``, ``seed``).

    Returns
    -------
    addon.core.accuracy.AccuracyReport
    """
    from .accuracy import mesh_accuracy

    site = site or ground_truth()
    positions = np.asarray(positions, dtype=np.float64) + np.asarray(offset, dtype=np.float64)
    return mesh_accuracy(positions, triangles, site.positions, site.triangles, **options)


def demo_settings(n_points: int = DEFAULT_N_POINTS, stations=DEFAULT_STATIONS, **overrides) -> ScannerSettings:
    """Scanner settings whose panoramas total about ``n_points`` grid cells over ``stations``.

    About 1-2 % of the cells are lost to dropouts on the dark seats, so the file holds slightly
    fewer points than cells.
    """
    if n_points < 8 * len(stations):
        raise ValueError(f"n_points must be at least {8 * len(stations)}, got {n_points}")
    base = ScannerSettings(**overrides)
    step = step_for_points(n_points // len(stations), base.azimuth_range, base.elevation_range)
    return dataclasses.replace(base, step=step)


def simulate_demo(n_points: int = DEFAULT_N_POINTS, seed: int = DEFAULT_SEED, stations=DEFAULT_STATIONS,
                  progress=None, site: theatre.Theatre | None = None, **overrides) -> Simulation:
    """Scan the theatre in memory (no file). ``overrides`` go to :class:`ScannerSettings`."""
    site = site or ground_truth()
    settings = demo_settings(n_points, stations, **overrides)
    return simulate_scans(site.positions, site.triangles, site.reflectivity(), site.colors(),
                          list(stations), settings, seed=seed, progress=progress,
                          source="scanreel demo theatre")
