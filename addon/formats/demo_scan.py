"""The demo scan and ground truth as files, in a cache folder the caller chooses.

:func:`default_scan_path` writes the two-station scan of :func:`addon.core.demo.simulate_demo`
as PTX (or E57) and :func:`ground_truth_path` the theatre mesh as PLY, each named by its
parameters (and :data:`addon.core.demo.DEMO_VERSION`), so a second call costs nothing. Files are
written atomically (:mod:`addon.formats.atomic`): an interrupted run leaves nothing under the
final name.

The cache folder comes from the caller. The Blender layer passes the extension's user folder,
``bpy.utils.extension_path_user(__package__, path="cache", create=True)``; scripts and tests pass
their own. With none given, :func:`user_cache_dir` is used: ``$SCANREEL_CACHE``, else
``$XDG_CACHE_HOME/scanreel``, else ``~/.cache/scanreel`` — never the extension's own folder,
which may be read-only once installed.

``python -m addon.formats.demo_scan [n_points] [--cache DIR] [--e57]`` makes the demo scan and
prints its path.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ..core.demo import (DEFAULT_N_POINTS, DEFAULT_SEED, DEFAULT_STATIONS, DEMO_VERSION,
                         ground_truth, simulate_demo)
from .ply import write_ply_mesh
from .ptx import write_ptx


def user_cache_dir() -> Path:
    """``$SCANREEL_CACHE`` if set, else ``$XDG_CACHE_HOME/scanreel``, else ``~/.cache/scanreel``."""
    env = os.environ.get("SCANREEL_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "scanreel"


def ground_truth_path(cache_dir=None, cell: float = 0.5) -> str:
    """Path of the ground-truth theatre as a binary PLY mesh in the cache, written if missing.

    Vertex colours are the material colours, and a ``material`` face property holds the row of
    :data:`addon.core.theatre.MATERIALS`; Blender's own PLY import and MeshLab read it, so a user
    can lay the truth over a reconstruction.
    """
    folder = Path(cache_dir) if cache_dir is not None else user_cache_dir()
    path = folder / f"theatre_truth_v{DEMO_VERSION}_{cell:g}.ply"
    if path.is_file():
        return str(path)
    folder.mkdir(parents=True, exist_ok=True)
    site = ground_truth(cell)
    # Every part owns its vertices, so a vertex takes the colour of any triangle using it.
    vertex_colors = np.zeros((len(site.positions), 3), np.uint8)
    vertex_colors[site.triangles.ravel()] = np.repeat(site.colors(), 3, axis=0)
    comment = f"ScanReel procedural theatre ground truth (demo v{DEMO_VERSION}, cell {cell:g} m)"
    write_ply_mesh(path, site.positions, site.triangles, vertex_colors=vertex_colors,
                   face_material=site.material_ids, comment=comment)
    return str(path)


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
        Folder for the cache (created). Default :func:`user_cache_dir`.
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
    folder = Path(cache_dir) if cache_dir is not None else user_cache_dir()
    path = folder / _cache_name(n_points, seed, stations, fmt, overrides)
    if path.is_file():
        return str(path)
    folder.mkdir(parents=True, exist_ok=True)
    sim = simulate_demo(n_points, seed, stations, progress=progress, **overrides)
    if progress is not None:
        progress(1.0, f"writing {sim.scan_set.n_points} points to {path.name}")
    sim.scan_set.source = str(path)
    if fmt == "ptx":
        write_ptx(path, sim.scan_set)
    else:
        from .e57_write import write_e57     # needs pye57: imported only for E57
        write_e57(path, sim.scan_set)
    return str(path)


def main(argv=None) -> int:
    """``python -m addon.formats.demo_scan [n_points] [--cache DIR] [--e57]``: make the demo scan, print its path."""
    import argparse

    parser = argparse.ArgumentParser(description="Generate the ScanReel demo theatre scan")
    parser.add_argument("n_points", nargs="?", type=int, default=DEFAULT_N_POINTS)
    parser.add_argument("--cache", default=None, help="cache folder (default: user_cache_dir())")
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
