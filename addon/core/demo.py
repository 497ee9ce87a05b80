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
import math

import numpy as np

from . import theatre
from .scanner import ScannerSettings, Simulation, Station, simulate_scans, step_for_points

#: Bump when the theatre, the scanner model or the file layout changes, to invalidate caches.
DEMO_VERSION = 2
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
               *, dense_max: bool = False, **options):
    """Accuracy of a mesh reconstructed from the demo scan against the theatre, in millimetres.

    Parameters
    ----------
    positions : (n, 3) float
        Reconstructed vertices; ``offset`` (3,) is added first (a Blender object's
        ``scanreel_offset``).
    triangles : (m, 3) int
        May be empty to score the points alone.
    dense_max : bool
        Take ``max_mm`` from :func:`dense_max_error` (fixed probes on every triangle that can
        hold the maximum) instead of the random samples, so it no longer moves with the
        sampling: one random sample per vertex missed chamfers of single large triangles and
        moved the maximum by +-20 mm between meshes that hardly differ.
    **options
        Passed to :func:`addon.core.accuracy.mesh_accuracy` (``n_surface_samples``, ``seed``,
        ``grid``).

    Returns
    -------
    addon.core.accuracy.AccuracyReport
    """
    from .accuracy import mesh_accuracy

    site = site or ground_truth()
    positions = np.asarray(positions, dtype=np.float64) + np.asarray(offset, dtype=np.float64)
    report = mesh_accuracy(positions, triangles, site.positions, site.triangles, **options)
    if dense_max and len(np.asarray(triangles).reshape(-1, 3)):
        worst = dense_max_error(positions, triangles, site=site, grid=options.get("grid"))
        report = dataclasses.replace(report, max_mm=1000.0 * worst.max_m)
    return report


@dataclasses.dataclass(frozen=True)
class DenseMax:
    """Result of :func:`dense_max_error` (metres).

    ``max_m`` is the largest distance found at a probe, ``bound_m`` an upper bound of the true
    maximum over the whole surface (the distance to the truth is 1-Lipschitz: no point is
    farther than its nearest probe plus the probe spacing), ``triangle`` the index of the
    triangle holding ``max_m`` and ``errors`` (m,) the probed maximum of each triangle: exact
    at the probes where ``probed``, else the largest corner distance (then known below
    ``max_m``).
    """

    max_m: float
    bound_m: float
    triangle: int
    errors: np.ndarray
    probed: np.ndarray


def _lattice(order: int) -> np.ndarray:
    """(k, 3) barycentric points i/order, j/order, k/order with i + j + k = order."""
    rows = [(i, j, order - i - j) for i in range(order + 1) for j in range(order + 1 - i)]
    return np.asarray(rows, np.float64) / order


def dense_max_error(positions, triangles, site: theatre.Theatre | None = None, grid=None, *,
                    order: int = 4, refine: int = 4, floor: float | None = None,
                    chunk: int = 2_000_000) -> DenseMax:
    """Largest distance from a mesh to the theatre, probed at fixed points of its triangles.

    Deterministic and dense: every triangle that can hold the maximum is probed on a
    barycentric lattice of ``order`` (15 points at 4: corners, edges, inside), and those whose
    probes plus the lattice spacing could still beat the largest value found are probed again
    on a lattice ``refine`` times finer. A triangle is skipped only when the distance bound
    (from its corners' distances and its longest edge) stays below ``floor`` (default: the
    largest corner distance), so it cannot hold the maximum.

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
        The mesh, in the theatre's frame (add any offset first).
    grid : TriangleGrid, optional
        The ground truth binned (:func:`~addon.core.spatial_grid.build_grid`).
    order, refine : int
        Lattice order of the first pass and the refinement factor.
    floor : float, optional
        Also probe every triangle whose bound exceeds this (metres; the largest corner
        distance when that is lower), so ``errors`` is exact for every triangle that may
        reach it (for counting the triangles over a tolerance).
    chunk : int
        Probes measured at a time (memory: about 100 bytes each).

    Returns
    -------
    DenseMax
    """
    from .distance import point_distances
    from .spatial_grid import build_grid

    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        raise ValueError("no triangles to probe")
    if order < 1 or refine < 1:
        raise ValueError(f"order and refine must be at least 1, got {order} and {refine}")
    if triangles.min() < 0 or triangles.max() >= len(positions):
        raise ValueError(f"triangles index outside 0..{len(positions) - 1}")
    if grid is None:
        site = site or ground_truth()
        grid = build_grid(site.positions, site.triangles)
    used = np.unique(triangles)
    corner = np.zeros(len(positions))
    corner[used] = point_distances(positions[used], grid=grid)
    cd = corner[triangles]
    corners = positions[triangles]
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
    errors = cd.max(axis=1)
    floor = float(errors.max()) if floor is None else min(float(floor), float(errors.max()))
    # no point of a triangle is farther than its longest edge from any corner, nor farther
    # than longest edge / sqrt(3) from its nearest corner (the circumradius of an acute
    # triangle with that longest side, half of it for an obtuse one)
    reach = np.minimum(cd.min(axis=1) + edges, cd.max(axis=1) + edges / math.sqrt(3.0))
    probed = reach > floor

    def probe(sel, lattice):
        out = np.empty(len(sel))
        per = max(1, chunk // len(lattice))
        for lo in range(0, len(sel), per):
            part = sel[lo:lo + per]
            q = np.einsum("kc,mcd->mkd", lattice, corners[part]).reshape(-1, 3)
            out[lo:lo + per] = point_distances(q, grid=grid).reshape(len(part), -1).max(axis=1)
        return out

    # the Lipschitz bound: unprobed, the nearest corner plus the longest edge; probed, the
    # largest probe plus the spacing (any point is within longest edge / order of a probe)
    bound = reach
    sel = np.flatnonzero(probed)
    if len(sel):
        errors[sel] = np.maximum(errors[sel], probe(sel, _lattice(order)))
        bound[sel] = errors[sel] + edges[sel] / order
        again = sel[bound[sel] > errors.max()]
        if len(again) and refine > 1:
            errors[again] = np.maximum(errors[again], probe(again, _lattice(order * refine)))
            bound[again] = errors[again] + edges[again] / (order * refine)
    bound = float(bound.max())
    worst = int(np.argmax(errors))
    return DenseMax(float(errors[worst]), bound, worst, errors, probed)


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
