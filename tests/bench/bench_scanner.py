"""Benchmark: the demo-site scanner at the seed paper's size, and the accuracy measure, with peers.

Run as a plain script (never in CI)::

    .venv/bin/python tests/bench/bench_scanner.py [--points 12600000] [--write-ptx] [--peer-rays 200000]

1. Scan the procedural theatre from the two default stations with enough grid cells for at least
   12 M points (the seed paper: 12 M points in two scans). Goal: under 2 minutes on the 2-core
   machine. ``--write-ptx`` also times writing the PTX (to a temporary folder, deleted after).
2. Ray casting side by side with Blender's ``mathutils.bvhtree.BVHTree.ray_cast`` (the peer an
   add-on author would reach for) on the same rays: time per ray, ratio, and agreement.
3. Scan-to-ground-truth distance side by side with MeshLab's Hausdorff sampling filter
   (``pymeshlab.get_hausdorff_distance``) on the same points: time, ratio, mean/RMS agreement.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from addon.core import demo  # noqa: E402
from addon.core.accuracy import mesh_accuracy, summarize  # noqa: E402
from addon.core.distance import point_distances  # noqa: E402
from addon.core.scanner import cast_rays  # noqa: E402
from addon.core.spatial_grid import build_grid  # noqa: E402


def peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=12_600_000,
                        help="grid cells over both stations (about 4.5 %% are lost to dropouts)")
    parser.add_argument("--write-ptx", action="store_true")
    parser.add_argument("--peer-rays", type=int, default=200_000)
    parser.add_argument("--accuracy-points", type=int, default=300_000)
    args = parser.parse_args(argv)

    t = time.perf_counter()
    site = demo.ground_truth()
    t_site = time.perf_counter() - t
    print(f"theatre: {site.n_triangles} triangles in {t_site:.2f} s")
    # Warm up (loads or compiles the numba kernels) so the timed runs measure the work only.
    t = time.perf_counter()
    demo.simulate_demo(2_000, site=site)
    point_distances(np.zeros((1, 3)), site.positions, site.triangles)
    print(f"numba kernels ready in {time.perf_counter() - t:.2f} s (cached after the first run)")

    # 1. The paper-sized scan.
    t = time.perf_counter()
    sim = demo.simulate_demo(args.points, site=site)
    t_scan = time.perf_counter() - t
    n = sim.scan_set.n_points
    phases = ", ".join(f"{k} {v:.1f} s" for k, v in sim.timings.items())
    print(f"scan: {args.points:,} cells -> {n:,} points over {len(sim.scan_set.scans)} stations in "
          f"{t_scan:.1f} s ({phases}); {n / t_scan / 1e6:.2f} M points/s; peak RSS {peak_gb():.1f} GB")
    print(f"  goal >= 12 M points in < 120 s: {'MET' if n >= 12_000_000 and t_scan < 120 else 'NOT MET'}")
    if args.write_ptx:
        from addon.formats.ptx import write_ptx

        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "theatre.ptx"
            t = time.perf_counter()
            write_ptx(path, sim.scan_set)
            t_write = time.perf_counter() - t
            size = path.stat().st_size / 1e6
        print(f"  write_ptx: {size:.0f} MB in {t_write:.1f} s ({size / t_write:.0f} MB/s)")
    del sim

    # 2. Ray casting vs Blender's BVHTree on the same rays from the first station.
    station = demo.DEFAULT_STATIONS[0]
    pose = station.pose()
    settings = demo.demo_settings(args.points)
    azimuths, elevations = settings.grid()
    n_cols = max(1, args.peer_rays // len(elevations))
    azimuths = azimuths[np.linspace(0, len(azimuths) - 1, n_cols).astype(int)]
    grid = build_grid(site.positions, site.triangles)
    t = time.perf_counter()
    hit_t, hit_tri = cast_rays(grid, pose[:3, 3], pose[:3, :3], azimuths, elevations)
    t_ours = time.perf_counter() - t
    n_rays = len(hit_t)
    try:
        import bpy  # noqa: F401  (mathutils comes with the bpy module)
        from mathutils import Vector
        from mathutils.bvhtree import BVHTree
    except ImportError:
        print("ray cast peer: mathutils not available, skipped")
    else:
        t = time.perf_counter()
        tree = BVHTree.FromPolygons(site.positions.tolist(), site.triangles.tolist(), all_triangles=True)
        t_tree = time.perf_counter() - t
        az = np.repeat(azimuths, len(elevations))
        el = np.tile(elevations, len(azimuths))
        local = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
        directions = (local @ pose[:3, :3].T).tolist()
        origin = Vector(pose[:3, 3])
        peer_t = np.full(n_rays, np.inf)
        t = time.perf_counter()
        for k, d in enumerate(directions):
            hit = tree.ray_cast(origin, Vector(d))
            if hit[0] is not None:
                peer_t[k] = hit[3]
        t_peer = time.perf_counter() - t
        agree = np.mean(np.abs(np.where(np.isfinite(peer_t), peer_t, -1) -
                               np.where(np.isfinite(hit_t), hit_t, -1)) < 1e-3)
        print(f"ray cast, {n_rays:,} rays: ScanReel grid+numba {t_ours * 1e6 / n_rays:.2f} us/ray, "
              f"Blender BVHTree.ray_cast {t_peer * 1e6 / n_rays:.2f} us/ray (+{t_tree:.2f} s build): "
              f"ratio {t_peer / t_ours:.1f}x; same hit distance (1 mm) on {agree * 100:.2f} % of rays")

    # 3. Accuracy of a scan against the ground truth vs MeshLab's Hausdorff filter.
    sim = demo.simulate_demo(args.accuracy_points, site=site)
    points = sim.scan_set.positions
    t = time.perf_counter()
    ours = mesh_accuracy(points, np.empty((0, 3), int), site.positions, site.triangles)
    t_ours = time.perf_counter() - t
    print(f"accuracy, {len(points):,} scan points -> truth: ScanReel {t_ours:.2f} s: {ours}")
    try:
        import pymeshlab
    except ImportError:
        print("accuracy peer: pymeshlab not installed (make venv-bench), skipped")
        return 0
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=points))
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=site.positions, face_matrix=site.triangles))
    t = time.perf_counter()
    peer = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=False,
                                     sampleedge=False, samplefauxedge=False, samplenum=len(points),
                                     maxdist=pymeshlab.PercentageValue(100.0))
    t_peer = time.perf_counter() - t
    print(f"  pymeshlab get_hausdorff_distance {t_peer:.2f} s: mean {peer['mean'] * 1000:.2f} mm, "
          f"RMS {peer['RMS'] * 1000:.2f} mm, max {peer['max'] * 1000:.2f} mm ({peer['n_samples']} samples); "
          f"ratio {t_peer / t_ours:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
