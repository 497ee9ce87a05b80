"""The kernels of the scan -> mesh -> simplify -> film chain, compiled ahead of its first run.

:func:`warm_chain` runs every numba kernel of the chain once on small generated data, so each
compiles (or loads from the cache) for exactly the argument types a real run passes. It reads
and writes scan files, so it sits above both ``addon.formats`` and ``addon.core`` (and, like
them, never imports bpy); :mod:`addon.core.kernel_cache` knows numba's cache and runs this
module in child processes by name (:data:`WARM_MODULE`) without importing it. This module
binds the two for the add-on's own chain:

* ``python -m addon.kernels warm [--jobs N]`` (``make kernels``, run by ``make film`` and
  ``make test``) fills a checkout's own cache for this machine's CPU, two processes at once.
* ``python -m addon.kernels build OUT`` (``make extension``) writes the generic-CPU seed the
  Linux zip ships as ``kernel_seed/`` (:func:`build_seed`).
* :func:`use_shipped_seed` (the installed extension's register) seeds the user's cache from
  it and compiles for this machine's CPU in the background (:func:`compile_for_host`).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from .core import kernel_cache
from .core.kernel_cache import EXTENSION_PACKAGE, ROOT

#: this module's name under the package root: what the compiling children import
WARM_MODULE = "addon.kernels"
#: the groups of :func:`warm_chain`: reading and meshing, and the simplifier (about equal
#: compile times, run side by side with ``jobs=2``), then the film's own chain, which finds
#: both in the cache and compiles only what they missed
GROUPS = ("scan", "simplify", "film")
#: a small group on its own (not part of the chain's default): the text parsers only, on a
#: four-line PTS file (a few seconds; the extension's first-use test seeds just these)
READ_GROUP = "read"


def warm_chain(group=None, work_dir=None, progress=None) -> None:
    """Run every numba kernel of the scan -> mesh -> simplify -> film chain once, so that each
    compiles (or loads from the cache) for the argument types a real run passes.

    ``group`` ``"scan"``: a 20 k-cell demo scan generated (the scanner kernels) and written as
    PTX, PTS, PLY and XYZ, each read back (the parsers), the PTX meshed with fusion as the film
    does and the PTS without a grid (Delaunay, normals); ``"simplify"``:
    :func:`addon.core.warmup.warm_up` for every method and both paths; ``"film"``: the demo
    read, meshed and simplified to 25 % by :func:`addon.core.reconstruct.reconstruct`, as
    ``render/movie.py`` does; ``"read"``: the text parsers on a three-point PTS file. None:
    scan, simplify and film. ``work_dir`` holds the generated files, shared by the groups (default: a
    temporary folder, removed).
    """
    say = progress or (lambda message: None)
    if group not in (None, READ_GROUP) + GROUPS:
        raise ValueError(f"kernel warm-up: unknown group {group!r}, expected one of {GROUPS}")
    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="scanreel-warm-") as tmp:
            return warm_chain(group, tmp, progress)
    from .core.reconstruct import reconstruct
    from .core.scanmesh import mesh_scan_set
    from .formats import demo_scan, read, write

    work = Path(work_dir)
    if group == READ_GROUP:
        (work / "tiny.pts").write_text("3\n0 0 0 0.5 10 20 30\n1 0 0 0.5 40 50 60\n"
                                       "0 1 0 0.5 70 80 90\n", encoding="ascii")
        _points_to_blender(read(work / "tiny.pts"))
        return
    if group in (None, "scan", "film"):
        t = time.perf_counter()
        # written atomically: the film group, started after the scan group, finds it whole
        scan_set = read(demo_scan.default_scan_path(work, n_points=20_000))
        say(f"demo scan generated and read ({time.perf_counter() - t:.1f} s)")
    if group in (None, "scan"):
        t = time.perf_counter()
        for name in ("demo.pts", "demo.ply"):
            write(work / name, scan_set)
            unstructured = read(work / name)
        # over two parse pieces (text.PIECE_BYTES), so the threaded whole-line kernels run
        # too, as on any real scan file of a few MB
        import numpy as np
        from .formats import text
        xyz = work / "demo.xyz"
        rows = np.tile(unstructured.positions[:1000], (3 * text.PIECE_BYTES // 25_000 + 1, 1))
        np.savetxt(xyz, rows, fmt="%.4f")
        read(xyz)
        _points_to_blender(unstructured)
        mesh_scan_set(unstructured)
        reconstruct(scan_set, 1.0, name="warm-up demo")
        say(f"PTS, PLY, XYZ read, demo meshed with and without its grid "
            f"({time.perf_counter() - t:.1f} s)")
    if group in (None, "simplify"):
        from .core import warmup
        t = time.perf_counter()
        warmup.warm_up()
        say(f"simplifier warmed up ({time.perf_counter() - t:.1f} s)")
    if group in (None, "film"):
        t = time.perf_counter()
        reconstruct(scan_set, 0.25, name="warm-up demo")
        say(f"demo meshed and simplified to 25 % ({time.perf_counter() - t:.1f} s)")


def _points_to_blender(scan_set) -> None:
    """The kernels the Blender import runs on a scan's points (bounds, float32 recentring)."""
    from .formats.filters import bounding_box, recentred_float32
    positions = scan_set.positions
    low, _ = bounding_box(positions)
    recentred_float32(positions, low)


def rounds(jobs=2, groups=None) -> list:
    """The processes :func:`kernel_cache.compile_chain` runs (see there): with ``jobs`` 1 one
    process runs every group; with 2 the scan and simplify groups run side by side, then the
    film group. ``groups`` (one process, in order) replaces the chain's groups."""
    if groups is not None:
        unknown = [g for g in groups if g not in GROUPS + (READ_GROUP,)]
        if unknown:
            raise ValueError(f"kernel warm-up: unknown group {unknown[0]!r}, expected one of "
                             f"{GROUPS + (READ_GROUP,)}")
        return [[tuple(groups)]]
    if jobs <= 1:
        return [[GROUPS]]
    return [[("scan",), ("simplify",)], [("film",)]]


def compile_chain(jobs=2, package="", env=None, root=ROOT, quiet=False, groups=None) -> float:
    """Run :func:`warm_chain` in child processes (:func:`rounds` ``jobs``, ``groups``) under
    ``package``'s module names (``""``: as a checkout); see
    :func:`kernel_cache.compile_chain`. Returns the wall seconds."""
    return kernel_cache.compile_chain(WARM_MODULE, rounds(jobs, groups), package, env, root, quiet)


def build_seed(out_dir, cpu_name="generic", package=EXTENSION_PACKAGE, jobs=2, root=ROOT,
               groups=None) -> dict:
    """The chain's kernel seed in ``out_dir`` (:func:`kernel_cache.build_seed`, :func:`rounds`
    ``jobs``, ``groups``); ``cpu_name`` None compiles for this machine's CPU (not portable).
    Returns the manifest."""
    return kernel_cache.build_seed(out_dir, WARM_MODULE, rounds(jobs, groups), cpu_name,
                                   package, root)


def compile_for_host(cache_dir, root=ROOT, package=None, groups=GROUPS, nice=10):
    """The chain's kernels compiled for this machine's CPU into ``cache_dir`` in a child at low
    priority (:func:`kernel_cache.start_background_compile`); returns its process or None."""
    return kernel_cache.start_background_compile(cache_dir, WARM_MODULE, groups, root, package,
                                                 nice)


def use_shipped_seed(cache_dir, root=ROOT, package=None, background=True) -> dict:
    """:func:`kernel_cache.use_shipped_seed` for the add-on's chain: with ``background``, the
    compile for this machine's CPU is :func:`compile_for_host`. Returns the seeding report."""
    host = (lambda: compile_for_host(cache_dir, root, package)) if background else None
    return kernel_cache.use_shipped_seed(cache_dir, root, package, host)


def main(argv=None) -> int:
    """``python -m addon.kernels warm [--jobs N]`` fills this checkout's kernel cache;
    ``build OUT [--cpu generic|host] [--package NAME]`` writes a seed; ``seed SEED CACHE`` copies
    a seed into a cache folder; ``check SEED`` says whether a seed fits."""
    ap = argparse.ArgumentParser(prog="python -m addon.kernels",
                                 description=main.__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    w = sub.add_parser("warm", help="compile the chain's kernels into this checkout's cache")
    w.add_argument("--jobs", type=int, default=2)
    w.add_argument("--stamp", default=None,
                   help="file recording what was compiled: skip the warm-up while the sources, "
                        "numba and the CPU are the same as then")
    b = sub.add_parser("build", help="write a seed folder")
    b.add_argument("out")
    b.add_argument("--cpu", default="generic", help="CPU name, or 'host' (default: generic)")
    b.add_argument("--package", default=EXTENSION_PACKAGE,
                   help=f"module names to compile under (default {EXTENSION_PACKAGE}; '' for a checkout)")
    b.add_argument("--jobs", type=int, default=2)
    b.add_argument("--groups", default=None,
                   help=f"comma-separated warm-up groups ({', '.join(GROUPS + (READ_GROUP,))}; "
                        "default: the whole chain)")
    s = sub.add_parser("seed", help="copy a seed into a numba cache folder")
    s.add_argument("seed")
    s.add_argument("cache")
    s.add_argument("--package", default=None)
    c = sub.add_parser("check", help="whether a seed fits this process and checkout")
    c.add_argument("seed")
    c.add_argument("--package", default=None)
    args = ap.parse_args(argv)
    if args.command == "warm":
        stamp = Path(args.stamp) if args.stamp else None
        digest = kernel_cache.checkout_digest(ROOT)
        if stamp is not None and stamp.is_file() and stamp.read_text().strip() == digest:
            print("kernel warm-up: up to date (sources, numba and CPU unchanged)")
            return 0
        seconds = compile_chain(args.jobs)
        print(f"kernel warm-up: {seconds:.1f} s")
        if stamp is not None:
            stamp.write_text(digest + "\n")
    elif args.command == "build":
        m = build_seed(args.out, None if args.cpu == "host" else args.cpu, args.package, args.jobs,
                       groups=args.groups.split(",") if args.groups else None)
        print(f"kernel seed: {len(m['files'])} files for {m['cpu_name']} ({m['triple']}, numba "
              f"{m['numba']}, package {m['package']!r}) in {args.out}, compiled in "
              f"{m['compile_seconds']} s")
    elif args.command == "seed":
        print(json.dumps(kernel_cache.seed_cache(args.seed, args.cache, package=args.package)))
    else:
        manifest, why = kernel_cache.check_seed(args.seed, package=args.package)
        print("fits" if manifest else f"does not fit: {why}")
        return 0 if manifest else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
