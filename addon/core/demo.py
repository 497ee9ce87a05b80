"""The demo site: the procedural theatre scanned from two stations, generated on demand and cached.

This is the default data of the tests, benchmarks and the README's main command (the seed
paper's Östgöta theatre scans are not available). :func:`default_scan_path` writes a two-station
PTX of :func:`addon.core.theatre.build_theatre` into a cache folder (``out/cache`` under the repo
root unless told otherwise), named by its parameters so a second call costs nothing; the
noise-free ground truth is :func:`ground_truth` (rebuilt in well under a second, deterministic).

The two stations stand in the central aisle of the stalls, 1.6 m up, each turned a little about
z so that registration is not trivially the identity; all six marker spheres
(:data:`MARKER_CENTRES`) are visible from both.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path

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
REPO_ROOT = Path(__file__).resolve().parents[2]


def default_cache_dir() -> Path:
    """``$SCANREEL_CACHE`` if set, else ``out/cache`` under the repository root."""
    env = os.environ.get("SCANREEL_CACHE")
    return Path(env) if env else REPO_ROOT / "out" / "cache"


def ground_truth(cell: float = 0.5) -> theatre.Theatre:
    """The ground-truth theatre mesh (positions, triangles, material ids, markers)."""
    return theatre.build_theatre(cell)


def ground_truth_path(cache_dir=None, cell: float = 0.5) -> str:
    """Path of the ground-truth theatre as a binary PLY mesh in the cache, written if missing.

    Vertex colours are the material colours, and a ``material`` face property holds the row of
    :data:`addon.core.theatre.MATERIALS`; Blender's own PLY import and MeshLab read it, so a user
    can lay the truth over a reconstruction.
    """
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"theatre_truth_v{DEMO_VERSION}_{cell:g}.ply"
    if path.is_file():
        return str(path)
    folder.mkdir(parents=True, exist_ok=True)
    site = ground_truth(cell)
    # Every part owns its vertices, so a vertex takes the colour of any triangle using it.
    vertex_colors = np.zeros((len(site.positions), 3), np.uint8)
    vertex_colors[site.triangles.ravel()] = np.repeat(site.colors(), 3, axis=0)
    vertices = np.empty(len(site.positions), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                                   ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for k, name in enumerate("xyz"):
        vertices[name] = site.positions[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        vertices[name] = vertex_colors[:, k]
    faces = np.empty(site.n_triangles, dtype=[("n", "u1"), ("v", "<i4", (3,)), ("material", "u1")])
    faces["n"] = 3
    faces["v"] = site.triangles
    faces["material"] = site.material_ids
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"comment ScanReel procedural theatre ground truth (demo v{DEMO_VERSION}, cell {cell:g} m)\n"
              f"element vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\n"
              f"element face {len(faces)}\n"
              "property list uchar int vertex_indices\nproperty uchar material\nend_header\n")
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as out:
            out.write(header.encode("ascii"))
            out.write(vertices.tobytes())
            out.write(faces.tobytes())
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return str(path)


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


def _cache_name(n_points, seed, stations, fmt, overrides) -> str:
    key = json.dumps({"v": DEMO_VERSION, "n": n_points, "seed": seed, "fmt": fmt,
                      "stations": [(s.name, list(s.origin), s.yaw) for s in stations],
                      "settings": sorted(overrides.items())}, sort_keys=True)
    digest = hashlib.sha1(key.encode()).hexdigest()[:10]
    return f"theatre_{n_points}_{seed}_{digest}.{fmt}"


def default_scan_path(cache_dir=None, n_points: int = DEFAULT_N_POINTS, *, seed: int = DEFAULT_SEED,
                      stations=DEFAULT_STATIONS, fmt: str = "ptx", progress=None, **overrides) -> str:
    """Path of the cached demo scan, generating it first if needed.

    Parameters
    ----------
    cache_dir : str or Path, optional
        Folder for the cache (created). Default :func:`default_cache_dir`.
    n_points : int
        Total grid cells over all stations (about as many points; 300 k by default, 12 M is the
        seed paper's size).
    seed : int
        Noise and dropout seed.
    stations : sequence of Station
    fmt : {"ptx", "e57"}
        Output format (E57 needs pye57).
    progress : callable(fraction, message), optional
        Called while scanning and when writing.
    **overrides
        Extra :class:`ScannerSettings` fields (not ``step``: that follows from ``n_points``).

    Returns
    -------
    str
        Path of the file: one block/scan per station, with poses; written atomically, so an
        interrupted run leaves no partial file under the final name.
    """
    if fmt not in ("ptx", "e57"):
        raise ValueError(f"demo scan format must be 'ptx' or 'e57', got {fmt!r}")
    if "step" in overrides:
        raise ValueError("the angular step follows from n_points; do not pass step")
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / _cache_name(n_points, seed, stations, fmt, overrides)
    if path.is_file():
        return str(path)
    folder.mkdir(parents=True, exist_ok=True)
    sim = simulate_demo(n_points, seed, stations, progress=progress, **overrides)
    if progress is not None:
        progress(1.0, f"writing {sim.scan_set.n_points} points to {path.name}")
    sim.scan_set.source = str(path)
    # Writing files belongs to addon.formats; the demo is the one core module that reaches up to
    # it (lazily), because callers want a real file to exercise the whole import chain.
    if fmt == "ptx":
        from ..formats.ptx import write_ptx
        write_ptx(path, sim.scan_set)
    else:
        from ..formats.e57_write import write_e57
        write_e57(path, sim.scan_set)
    return str(path)


def main(argv=None) -> int:
    """``python -m addon.core.demo [n_points] [--cache DIR] [--e57]``: make the demo scan, print its path."""
    import argparse

    parser = argparse.ArgumentParser(description="Generate the ScanReel demo theatre scan")
    parser.add_argument("n_points", nargs="?", type=int, default=DEFAULT_N_POINTS)
    parser.add_argument("--cache", default=None, help="cache folder (default out/cache)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--e57", action="store_true", help="write E57 instead of PTX")
    args = parser.parse_args(argv)
    start = time.perf_counter()

    def report(fraction, message):
        print(f"\r[{fraction * 100:5.1f} %] {message:<60}", end="", flush=True)

    path = default_scan_path(args.cache, args.n_points, seed=args.seed,
                             fmt="e57" if args.e57 else "ptx", progress=report)
    print(f"\n{path} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
