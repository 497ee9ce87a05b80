"""Delaunay benchmark: ours against Shewchuk's Triangle and scipy (Qhull), side by side.

Run as a plain script (never in CI)::

    .venv/bin/python tests/bench/bench_delaunay.py [--full] [--out out/bench] [--sizes ...]

Every case runs in its own subprocess, so the peak memory (``ru_maxrss``) is that case's
alone; the input points are generated inside the subprocess (their own memory is printed as
``base``). Prints seconds, peak MB and the ratio to Triangle per case, the growth exponent of
our time over n, the numba compile time (cold cache) against a warm start, a structured
12 M-point grid scan meshed by :func:`addon.core.scanmesh.mesh_scan_set`, and writes a
log-log plot of time against n (``delaunay_scaling.png``) into ``--out``.

``--full`` adds 12 M points (minutes and GBs: Triangle 2.1 GB, scipy is skipped above
``--scipy-max``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


# --- workers (run in a subprocess) -----------------------------------------------------------------

def make_points(dist: str, n: int, seed: int = 0):
    import numpy as np

    rng = np.random.default_rng(seed)
    if dist == "uniform":
        return rng.random((n, 2))
    if dist == "gaussian":
        return rng.normal(size=(n, 2))
    if dist == "grid":                        # exactly cocircular everywhere
        k = int(math.ceil(math.sqrt(n)))
        x, y = np.meshgrid(np.arange(k, dtype=float), np.arange(k, dtype=float))
        return np.column_stack([x.ravel(), y.ravel()])[:n]
    if dist == "jittered":                    # scan-like: a grid with small noise, big offset
        k = int(math.ceil(math.sqrt(n)))
        x, y = np.meshgrid(np.arange(k, dtype=float), np.arange(k, dtype=float))
        pts = np.column_stack([x.ravel(), y.ravel()])[:n] * 0.01
        return pts + rng.normal(scale=1e-4, size=pts.shape) + [4.5e5, 5.2e6]
    if dist == "degenerate":                  # collinear runs, cocircular rings, duplicates
        m = n // 4
        t = rng.random(m)
        line = np.column_stack([t, 0.5 * t + 0.25])
        theta = rng.integers(0, 1 << 16, m) * (2 * np.pi / (1 << 16))
        ring = np.column_stack([0.5 + 0.25 * np.cos(theta), 0.5 + 0.25 * np.sin(theta)])
        uniform = rng.random((n - 3 * m, 2))
        dup = uniform[rng.integers(0, len(uniform), m)]
        return np.vstack([line, ring, uniform, dup])
    raise ValueError(dist)


def worker(lib: str, dist: str, n: int) -> dict:
    import numpy as np

    points = make_points(dist, n)
    base_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if lib == "ours":
        sys.path.insert(0, str(ROOT))
        from addon.core.delaunay import triangulate

        t0 = time.perf_counter()
        triangulate(np.random.default_rng(1).random((100, 2)))     # load the compiled kernels
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        triangles, _ = triangulate(points)
        seconds = time.perf_counter() - t0
        m = len(triangles)
    elif lib == "triangle":
        import triangle

        load = 0.0
        t0 = time.perf_counter()
        m = len(triangle.triangulate({"vertices": points})["triangles"])
        seconds = time.perf_counter() - t0
    elif lib == "scipy":
        from scipy.spatial import Delaunay

        load = 0.0
        t0 = time.perf_counter()
        m = len(Delaunay(points).simplices)
        seconds = time.perf_counter() - t0
    else:
        raise ValueError(lib)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"lib": lib, "dist": dist, "n": n, "seconds": seconds, "peak_mb": peak_mb,
            "base_mb": base_mb, "triangles": m, "load_s": load}


def grid_scan_worker(rows: int, cols: int) -> dict:
    """A structured room scan of rows x cols returns, meshed from its grid."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from addon.core.scanmesh import mesh_scan_set
    from addon.core.scanset import Scan, ScanSet

    az = np.arange(cols) * (2 * np.pi / cols)
    el = np.radians(np.linspace(-55, 85, rows))
    lo, hi, origin = np.array([-4.0, -3, -1.5]), np.array([6.0, 5, 2.5]), np.array([0.2, 0.4, 0.1])
    positions = np.empty((rows * cols, 3))
    for r in range(rows):                      # row by row: bounded temporaries
        d = np.column_stack([np.cos(el[r]) * np.cos(az), np.cos(el[r]) * np.sin(az),
                             np.full(cols, np.sin(el[r]))])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.nanmin(np.where(d > 0, (hi - origin) / d, np.where(d < 0, (lo - origin) / d, np.inf)),
                          axis=1)
        positions[r * cols:(r + 1) * cols] = origin + d * t[:, None]
    keep = np.random.default_rng(0).random(rows * cols) > 0.01     # 1 % lost returns
    cells = np.flatnonzero(keep)
    pose = np.eye(4)
    pose[:3, 3] = origin
    scan_set = ScanSet(positions[cells], None, None, None,
                       [Scan("room", pose, origin, 0, len(cells), (rows, cols), cells)])
    del positions
    base_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    _, triangles, _ = mesh_scan_set(scan_set)
    seconds = time.perf_counter() - t0
    return {"lib": "grid_scan", "n": int(len(cells)), "seconds": seconds, "triangles": len(triangles),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "base_mb": base_mb}


def compile_worker() -> dict:
    """First call with an empty numba cache (compile) against a second process (cache hit)."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    t0 = time.perf_counter()
    from addon.core.delaunay import triangulate

    triangulate(np.random.default_rng(1).random((1000, 2)))
    return {"first_call_s": time.perf_counter() - t0}


# --- driver --------------------------------------------------------------------------------------------

def run_case(args, env=None, timeout=3600):
    cmd = [sys.executable, __file__, "--worker", *map(str, args)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="add 12 M points (minutes, GBs)")
    parser.add_argument("--sizes", type=int, nargs="*", default=None)
    parser.add_argument("--dists", nargs="*", default=["uniform", "gaussian", "grid", "jittered",
                                                       "degenerate"])
    parser.add_argument("--scipy-max", type=int, default=1_000_000,
                        help="largest n given to scipy (4 M takes a minute and 3 GB)")
    parser.add_argument("--grid-scan", type=int, nargs=2, default=(3000, 4000), metavar=("ROWS", "COLS"))
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench")
    parser.add_argument("--worker", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.worker is not None:
        kind = args.worker[0]
        if kind == "compile":
            result = compile_worker()
        elif kind == "grid_scan":
            result = grid_scan_worker(int(args.worker[1]), int(args.worker[2]))
        else:
            result = worker(kind, args.worker[1], int(args.worker[2]))
        print(json.dumps(result))
        return

    sizes = args.sizes or ([100_000, 1_000_000, 4_000_000] + ([12_000_000] if args.full else []))
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores; each case in its own process")

    with tempfile.TemporaryDirectory() as cache:
        cold = run_case(["compile"], env={**os.environ, "NUMBA_CACHE_DIR": cache})
        warm = run_case(["compile"], env={**os.environ, "NUMBA_CACHE_DIR": cache})
    print(f"numba: first call with an empty cache {cold.get('first_call_s', float('nan')):.1f} s "
          f"(compile), with the cache {warm.get('first_call_s', float('nan')):.2f} s")
    run_case(["compile"])                     # fill the normal cache for the runs below

    results = []
    header = f"{'dist':<11}{'n':>11}  {'lib':<9}{'seconds':>9}{'peak MB':>9}{'base MB':>9}{'tris':>11}  ratio"
    print(header)
    for dist in args.dists:
        for n in sizes:
            if dist != "uniform" and n > 4_000_000:
                continue
            row = {}
            for lib in ("ours", "triangle", "scipy"):
                if lib == "scipy" and n > args.scipy_max:
                    continue
                r = run_case([lib, dist, n])
                if "error" in r:
                    print(f"{dist:<11}{n:>11,}  {lib:<9} failed: {r['error']}")
                    continue
                row[lib] = r
                results.append(r)
            for lib, r in row.items():
                ratio = ""
                if lib == "ours" and "triangle" in row:
                    ratio = f"ours/triangle time {r['seconds'] / row['triangle']['seconds']:.2f}, " \
                            f"peak {r['peak_mb'] / row['triangle']['peak_mb']:.2f}"
                    if "scipy" in row:
                        ratio += f"; ours/scipy time {r['seconds'] / row['scipy']['seconds']:.3f}"
                print(f"{dist:<11}{n:>11,}  {lib:<9}{r['seconds']:>9.3f}{r['peak_mb']:>9.0f}"
                      f"{r['base_mb']:>9.0f}{r['triangles']:>11,}  {ratio}")

    ours = sorted((r["n"], r["seconds"]) for r in results if r["lib"] == "ours" and r["dist"] == "uniform")
    if len(ours) >= 2:
        (n0, t0), (n1, t1) = ours[0], ours[-1]
        print(f"growth, ours uniform {n0:,} -> {n1:,}: time ~ n^{math.log(t1 / t0) / math.log(n1 / n0):.3f}")
    tri = sorted((r["n"], r["seconds"]) for r in results if r["lib"] == "triangle" and r["dist"] == "uniform")
    if len(tri) >= 2:
        (n0, t0), (n1, t1) = tri[0], tri[-1]
        print(f"growth, triangle uniform {n0:,} -> {n1:,}: time ~ n^{math.log(t1 / t0) / math.log(n1 / n0):.3f}")

    rows, cols = args.grid_scan
    g = run_case(["grid_scan", rows, cols])
    if "error" in g:
        print(f"grid scan {rows} x {cols}: failed: {g['error']}")
    else:
        print(f"structured grid scan {rows} x {cols} ({g['n']:,} returns): mesh_scan_set "
              f"{g['seconds']:.2f} s, {g['triangles']:,} triangles, peak {g['peak_mb']:.0f} MB "
              f"(scan set alone {g['base_mb']:.0f} MB)")
    plot(results, args.out)


def plot(results, out: Path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plot")
        return
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for lib, style in (("ours", "o-"), ("triangle", "s--"), ("scipy", "^:")):
        pts = sorted((r["n"], r["seconds"]) for r in results if r["lib"] == lib and r["dist"] == "uniform")
        if pts:
            ax.loglog(*zip(*pts), style, label={"ours": "ScanReel (numba Bowyer-Watson/Lawson)",
                                                "triangle": "Shewchuk's Triangle",
                                                "scipy": "scipy.spatial.Delaunay (Qhull)"}[lib])
    ax.set_xlabel("points (uniform in the unit square)")
    ax.set_ylabel("seconds")
    ax.set_title("2D Delaunay: time against n")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    path = out / "delaunay_scaling.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"plot: {path}")


if __name__ == "__main__":
    main()
