"""Benchmark: one fused surface from the demo's two stations against the theatre's ground truth.

Run as a plain script (never in CI)::

    .venv/bin/python tests/bench/bench_fusion.py [--points 300000] [--peers] [--simplify]
    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_fusion.py --points 4000000 --peers
    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_fusion.py --scale 12600000
    .venv/bin/python tests/bench/bench_fusion.py --zipper-table [--points 300000]
    .venv/bin/python tests/bench/bench_fusion.py --worst 20 [--options '{"zipper": true}']

Every mesh is scored with :func:`addon.core.demo.score_mesh` (distance from the mesh's vertices
and area-weighted surface samples to the theatre, mm; the max from fixed probes on every
triangle that can hold it, :func:`addon.core.demo.dense_max_error`). Goals (issue 14):

1. fused mesh RMS at most 0.6x the raw points' RMS, p95 no higher than the raw points', max
   under 50 mm;
2. simplified to 10 % (quadric), RMS still no higher than the raw points';
3. no double layers: under 1 % of the mesh area has another layer of the same mesh within 3
   sigma (the scanner's range noise at that range) along its normal
   (:func:`addon.core.fuse.double_layer_fraction`);
4. ``--peers``: screened Poisson on the raw points, side by side in the same run: pymeshlab's
   ``generate_surface_reconstruction_screened_poisson`` and Open3D's
   ``create_from_point_cloud_poisson``, normals estimated by Open3D (30 nearest neighbours) and
   oriented towards each point's own scanner; their time includes the normals. Ours at most
   their RMS and their time. Poisson closes every hole with invented surface, so it is scored
   as is and also with Open3D's usual trim (vertices below the 5 % density quantile removed);
5. ``--scale N``: fused meshing within 2x the time of today's per-station ``mesh_scan_set``
   (``fuse=False``) at N points and within 10 GB peak, each in a fresh process.

Time and memory (``--scale``; flock, shared 2-core machine; the wall ratio moves with the load:
at load 5-6 the 12 M per-station run took 54 s, at load 2-3 8-9 s). One hold, ``--repeats 1``,
load 2-3: 12 M (``--scale 12600000``, 12,030,750 points) before the block-fit denoising
(6b402ed): per-station 9.0 s (CPU 8.8), fused 91.9 s (CPU 99.0), ratio **10.3** (CPU 11.3), peak
8.28 GB; with it and the hole closing's CSR (455ecca + 4788e92's denoise.py): 7.7 s (CPU 7.2)
vs 69.6 s (CPU 85.7), ratio **9.0** (CPU 11.9), peak 8.24 GB (goal 2: not met). 4 M, same hold:
2.9 vs 35.0 s (CPU 30.3), ratio 11.9 -> 3.1 vs 34.1 s (CPU 26.6), ratio 10.9, peak 2.80 GB.
With the layer pass (0ac8c29, ``drop_layers`` on by default; 4788e92 on main, load 3): 12 M
8.5 vs 359.9 s (CPU 403), ratio **42**, peak **9.79 GB** (goal 10 GB); 4 M 2.7 vs 73.7 s, of
which ``layers._covered_kernel`` alone 40.4 of 70.6 s under cProfile. Where the 4 M fusion's
time goes without it (cProfile, load 1.9, 18.7 s): denoising 5.3 s (the robust kernel on the 55 %
of windows that are not one surface 3.4, the block decision and acceptance 1.6, the block sums
0.3), split_crease_edges 2.0, mesh_station 1.9 (the per-station chain's own meshing), hole
closing 1.85, the driver's own numpy 1.9, blend planes 1.1, plane re-selection 0.9, borrowing
0.8, cover 0.5, depth jumps 0.4, support 0.4: ten passes each about as costly as the meshing, so
2x needs each several times faster (or fused into one range-image walk), not one of them. The
zipper options (``one_sided_borders=True, zipper=True``) at 4 M on 356a09e, before the
zipper's speed-ups 72493c2 and 40da4b9: 103.5 -> 218.2 s (zipper_borders 98.9 s wall, 63.4 CPU
s; under cProfile 85 s: pinch checks 26, build_grid 22, vertex frames 21, matching 10).

Measured with the dense max (demo.dense_max_error; shared machine, load about 6, one run
each): 300 k, on e6fe357: RMS 3.68, p95 7.61, max 81.1 mm (at most 98.8 anywhere), 73 triangles
over 50 mm, 269 over 40 mm, double layers 0.30 %; with the second crossing edges split and the
crease test at each end's own error (60b2eeb): RMS 3.67, p95 7.58, max 81.1 mm (a wall meeting
the vaulted ceiling above the proscenium at an owner border: the lone corner across the border
has no plane), 60 over 50 mm, 256 over 40 mm, 0.29 %. 4 M (flock, fusion and scoring in
separate holds): before RMS 3.095, p95 6.461, max 70.4 mm (bound 82.4), 29 over 50 mm, 133 over
40 mm, fused in 124.6 s, peak 3.14 GB; after RMS 3.095, p95 6.464, max 70.4 mm, 30 over 50 mm,
134 over 40 mm, 178.2 s (a more loaded moment), peak 3.30 GB; the worst at (-9.88, 25.91, 3.65),
the triple corner of side wall, rear wall and balcony 1's underside.

``--worst N`` (the diagnosis of the max: the fused mesh's N worst triangles, dense probes).
Now (9ec1a06, flock, load 1.4-2.6): 4 M RMS 2.82, p95 5.86, max **46.4 mm** (bound 53.2), **0**
triangles over 50 mm, 49 over 40 mm, double layers 0.50 %, complete 39.3 % (goal met); 300 k
RMS 3.55, p95 7.50, max **79.5 mm** (bound 98.8), **20** over 50 mm, 172 over 40 mm, 0.30 %,
complete 34.5 % (not met). How (each pair from one run): the theatre's balcony slabs once
stopped short of the rear corners (2a37fbd, demo v2: the 4 M max 70.4 -> 53.9 mm, 32 -> 8 over
50 mm); planes fitted across a crease re-selected and dropped by their scatter (a4a0ec1) and
lone range outliers left out as one-beam jumps (9ec1a06): on bfb5e43, 300 k 28 -> 18 over 50
mm, 197 -> 169 over 40, RMS 3.557 -> 3.531, p95 7.51 -> 7.46, complete 34.34 -> 34.35 %; 4 M
(before 0ac8c29) 53.9 -> 46.4 mm, 8 -> 0 over 50 mm. Left at 300 k: concave corners with one
side seen grazing (edges of 150-600 mm there), e.g. the stage wall under the vault's crown
(79.5 mm: that side has no fitted plane within 3 pixels, only the wall's and blends), and
unfitted corners that borrowed the other side's plane.

Earlier (loaded shared machine, load 7-9, each figure from one run; after the range outliers
left the mesh, 0f810f5): 300 k fused RMS 3.68 mm (3.73 before), p95 7.61 (7.67), max 60.8 mm
(82.8; one random sample per vertex: a denser check, 10 probes per triangle, still finds a
77.5 mm chamfer at the rear wall under balcony 1 and 29 triangles with a probe over 50 mm, 147
over 40 mm, 159 before), double layers 0.30 %, complete 34.4 % (34.5). 4 M (one lock hold, warmed
up on 20 k): RMS 3.10 (3.30), p95 6.46 (6.62), max 62.9 mm (60.5: the same sampling; the dense
check, run just before this change, found as worst 65 mm triangles seen at 80-82 degrees with
edges of 5-7 beam footprints at the triple corner of a side wall, the rear wall and balcony 1's
underside, from station 1, and next the outlier corners now left out; 93 triangles over 50 mm), fused
207.6 s against 22.9 s for the per-station mesh_scan_set (ratio 9.1), peak 3.29 GB. Where the
4 M fusion's time goes (cProfile, 224.9 s, load about 8): range-image denoising 83.5 s, blend
planes 21.4 s, plane re-selection 16.1 s (13.2 s in its kernel; at 300 k the numpy version
took 5.6 s, the kernel 0.9 s), hole closing 14.7 s, support 9.8 s, borrowing 9.3 s, crease
splitting 8.8 s, the driver's own numpy 12.7 s. Option one_sided_borders on the 300 k demo: RMS
3.67, double layers 0.16 %, complete 33.3 % (off by default: see fuse_scan_set). Before: 300 k RMS
3.73, p95 7.67, max 82.8 mm, 16.0 s against 2.6 s per station; 4 M RMS 3.30, p95 6.62, max 60.5
mm (101.3 before the averaging pull was capped), 83.3 s, peak 3.1 GB. Peers at 4 M, depth 11, each
alone under a 560 s limit: pymeshlab and Open3D did not finish (normals 58 s and 78 s, then
Poisson cut off).

``--zipper-table``: the station-border options of :func:`fuse_scan_set` side by side, on the
ten bunny range scans (bun.conf, scored against Stanford's bun_zipper: distances of the fused
vertices, bun_zipper's vertices within 1 mm) and on the demo scan (scored against the theatre,
completeness as below): parts (faces joined through shared edges), the largest part's share of
the area, double layers, RMS / p95, coverage, and the area kept and the RMS after quadric
simplification to 1 % (a patchwork's pieces each lose their rim).

Completeness is printed too (share of uniform ground-truth samples within 2 cm of the mesh; the
parts no station saw count against every mesh alike), so a mesh cannot win by leaving things out.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core import demo  # noqa: E402
from addon.core.distance import point_distances, sample_surface  # noqa: E402
from addon.core.fuse import double_layer_fraction, fuse_scan_set  # noqa: E402
from addon.core.scanmesh import mesh_scan_set  # noqa: E402
from addon.core.spatial_grid import build_grid  # noqa: E402


#: Size of the demo scan the timed runs are warmed up on.
WARMUP_POINTS = 20_000


def peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def station_of(scan_set, birth):
    starts = np.array([s.start for s in scan_set.scans])
    return np.searchsorted(starts, birth, side="right") - 1


def noise_thickness(sim, positions, triangles, birth, sigmas=3.0):
    """Per triangle: ``sigmas`` x the scanner's range noise at the range of its first corner."""
    ss = sim.scan_set
    origins = np.array([s.origin for s in ss.scans])
    first = birth[triangles[:, 0]]
    ranges = np.linalg.norm(positions[triangles[:, 0]] - origins[station_of(ss, first)], axis=1)
    return sigmas * sim.settings.sigma(ranges)


def completeness(positions, triangles, truth_samples, reach=0.02):
    """Share of ``truth_samples`` within ``reach`` of the mesh."""
    if len(triangles) == 0:
        return 0.0
    grid = build_grid(positions, triangles)
    return float((point_distances(truth_samples, grid=grid) <= reach).mean())


def worst_triangles(sim, positions, triangles, birth, report, dense, grid, n=20):
    """Lines describing the ``n`` triangles farthest from the theatre (``dense``: a
    :class:`addon.core.demo.DenseMax` of the mesh), worst first.

    Per triangle: its probed error and centroid, the angle between its normal and the beam of
    the first corner's station (incidence, degrees) and its edge lengths (mm); per corner: the
    station (``x`` marks a crease point, born of that station's point; ``L`` a plane lent by
    another station), the corner's own
    distance to the theatre (mm) and its plane as the support test judged it (``-``: none,
    else the angle between the plane's normal and the triangle's, degrees; from
    ``report.planes``).
    """
    from addon.core.distance import point_distances

    ss = sim.scan_set
    origins = np.array([s.origin for s in ss.scans], np.float64)
    station = station_of(ss, birth)
    measured = len(positions) - report.n_crease_points
    normals = report.planes[0] if report.planes is not None else np.zeros((len(positions), 3))
    order = np.argsort(-dense.errors, kind="stable")[:n]
    corners = positions[triangles[order]]
    corner_error = point_distances(corners.reshape(-1, 3), grid=grid).reshape(-1, 3)
    lines = []
    for row_, t in enumerate(order):
        c = corners[row_]
        cross = np.cross(c[1] - c[0], c[2] - c[0])
        tn = cross / max(np.linalg.norm(cross), 1e-300)
        beam = c.mean(0) - origins[station[triangles[t, 0]]]
        incidence = math.degrees(math.acos(min(1.0, abs(beam @ tn) / np.linalg.norm(beam))))
        edges = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
        parts = []
        for k, v in enumerate(triangles[t]):
            nv = normals[v]
            plane = "-" if not np.abs(nv).sum() else f"{math.degrees(math.acos(min(1.0, abs(nv @ tn)))):.0f}d"
            mark = "x" if v >= measured else ("L" if report.planes is not None and report.planes[2][v] else "")
            parts.append(f"s{station[v]}{mark} {1000 * corner_error[row_, k]:4.1f}mm {plane:>4}")
        lines.append(f"{1000 * dense.errors[t]:6.1f} mm at {np.array2string(c.mean(0), precision=2)} "
                     f"inc {incidence:4.1f}d edges {'/'.join(f'{1000 * e:.0f}' for e in edges)} | "
                     + " | ".join(parts))
    return lines


def row(name, report, seconds=None, extra=""):
    t = "" if seconds is None else f"{seconds:7.1f} s"
    print(f"{name:<34} RMS {report.rms_mm:6.2f}  p95 {report.p95_mm:6.2f}  max {report.max_mm:7.1f} mm"
          f"  {t}  {extra}")


def edge_parts(positions, triangles):
    """Number of parts of a mesh whose faces are joined through shared edges (a vertex where two
    pieces touch joins nothing: the simplifier splits it), and the largest part's area share."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t = np.asarray(triangles, np.int64)
    n = len(positions)
    und = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, edge = np.unique(und[:, 0] * n + und[:, 1], return_inverse=True)
    face = np.tile(np.arange(len(t)), 3)
    size = len(t) + int(edge.max()) + 1
    graph = coo_matrix((np.ones(len(face)), (face, len(t) + edge.ravel())), shape=(size, size))
    _, label = connected_components(graph, directed=False)
    area = mesh_area(positions, t, per_face=True)
    _, part = np.unique(label[:len(t)], return_inverse=True)
    per_part = np.bincount(part, area)
    return len(per_part), float(per_part.max() / per_part.sum())


def mesh_area(positions, triangles, per_face=False):
    t = np.asarray(triangles, np.int64)
    p = np.asarray(positions, np.float64)
    a = 0.5 * np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1)
    return a if per_face else float(a.sum())


#: the station-border options compared by --zipper-table
BORDER_OPTIONS = (("two-sided, no layer pass", {"one_sided_borders": False, "drop_layers": False, "zipper": False}),
                  ("one-sided, no layer pass", {"one_sided_borders": True, "drop_layers": False, "zipper": False}),
                  ("one-sided, layer pass", {"one_sided_borders": True, "drop_layers": True, "zipper": False}),
                  ("one-sided, layer pass, zipped", {"one_sided_borders": True, "drop_layers": True, "zipper": True}))


def zipper_table(n_points: int) -> None:
    """Print the table of ``--zipper-table`` (see the module docstring)."""
    import inspect
    import os

    from addon.core.simplify import simplify
    from addon.formats import read

    sys.path.insert(0, str(ROOT / "tests"))
    from meshes import read_ascii_ply

    defaults = {k: v.default for k, v in inspect.signature(fuse_scan_set).parameters.items()}
    data = Path(os.environ.get("SCANREEL_SHARED_DATA", ROOT.parent / "shared" / "data"))

    def line(case, name, opts, p, t, rep, rms, p95, top, cover, dl, simplified_rms):
        is_default = all(defaults[k] == v for k, v in opts.items())
        parts, big = edge_parts(p, t)
        ps, ts = simplify(p, t, target_ratio=0.01)[:2]
        kept = mesh_area(ps, ts) / mesh_area(p, t)
        print(f"{case:<6} {name + (' (default)' if is_default else ''):<40} {parts:>6,} {100 * big:6.1f} % "
              f"{100 * dl:6.2f} % {rms:8.4f} {p95:8.4f} {top:7.2f} {100 * cover:7.2f} % {100 * kept:6.1f} % "
              f"{simplified_rms(ps, ts):8.3f}   {rep.n_zipper_triangles:>6,} {rep.n_gap_triangles:>6,}", flush=True)

    print("machine shared: timings not compared here; double layers sampled (bunny 200 k samples, +-0.02 %)")
    print(f"{'case':<6} {'fuse_scan_set':<40} {'parts':>6} {'largest':>8} {'2 layers':>8} {'RMS':>8} "
          f"{'p95':>8} {'max':>7} {'covered':>9} {'1 %: area':>8} {'1 %: RMS':>8}   {'zipper':>6} {'gaps':>6}")
    scans = read(data / "stanford-bunny-range" / "bun.conf")
    truth_p, truth_t = read_ascii_ply(data / "stanford-bunny-mesh" / "bun_zipper.ply")
    truth = build_grid(truth_p, truth_t)

    def bunny_rms(p, t):
        return float(np.sqrt(np.mean(point_distances(p, grid=truth) ** 2)) * 1e3)

    for name, opts in BORDER_OPTIONS:
        p, t, _, rep = fuse_scan_set(scans, **opts)
        d = point_distances(p, grid=truth) * 1e3
        cover = float((point_distances(truth_p, grid=build_grid(p, t)) <= 1e-3).mean())
        dl = double_layer_fraction(p, t, 3 * 0.28e-3, n_samples=200_000)
        line("bunny", name, opts, p, t, rep, float(np.sqrt(np.mean(d ** 2))), float(np.percentile(d, 95)),
             float(d.max()), cover, dl, bunny_rms)
    print("  (bunny: mm from the fused vertices to bun_zipper, max at a vertex; covered: bun_zipper's vertices within "
          "1 mm; thickness 3 x 0.28 mm)")
    site = demo.ground_truth()
    grid = build_grid(site.positions, site.triangles)
    sim = simulate_cached(n_points)
    truth_samples = sample_surface(site.positions, site.triangles, 200_000, seed=1)

    def demo_rms(p, t):
        return demo.score_mesh(p, t, site=site, grid=grid).rms_mm

    for name, opts in BORDER_OPTIONS:
        p, t, b, rep = fuse_scan_set(sim.scan_set, **opts)
        sc = demo.score_mesh(p, t, site=site, grid=grid, dense_max=True)
        dl = double_layer_fraction(p, t, noise_thickness(sim, p, t, b))
        line(f"{n_points // 1000} k", name, opts, p, t, rep, sc.rms_mm, sc.p95_mm, sc.max_mm,
             completeness(p, t, truth_samples), dl, demo_rms)
    print(f"  (demo, {sim.scan_set.n_points:,} points: mm to the theatre, score_mesh, max from dense probes; covered: "
          "theatre samples within 2 cm)")


def peers(sim, score, truth_samples, depth, which=("open3d", "pymeshlab")):
    """Screened Poisson of pymeshlab and Open3D on the raw points: yields (name, report, seconds,
    completeness) as each is done (a run cut short by its time limit still shows the first).
    ``which``: the peers to run, in that order."""
    import open3d as o3d
    import pymeshlab

    ss = sim.scan_set
    t0 = time.perf_counter()
    normals = np.zeros_like(ss.positions)
    for scan in ss.scans:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ss.positions[scan.slice]))
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
        cloud.orient_normals_towards_camera_location(np.asarray(scan.origin, float))
        normals[scan.slice] = np.asarray(cloud.normals)
    t_normals = time.perf_counter() - t0
    print(f"  peer normals (Open3D, 30 NN, towards each scanner): {t_normals:.1f} s")

    for peer in which:
        # a run killed by its time limit still shows how far each peer got
        print(f"  {peer}: started at {time.strftime('%H:%M:%S')}", flush=True)
        if peer == "open3d":
            t0 = time.perf_counter()
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ss.positions))
            cloud.normals = o3d.utility.Vector3dVector(normals)
            mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=depth)
            t_o3d = time.perf_counter() - t0 + t_normals
            p = np.asarray(mesh.vertices)
            t = np.asarray(mesh.triangles)
            yield ((f"Open3D Poisson depth {depth}", score(p, t), t_o3d, completeness(p, t, truth_samples)))
            densities = np.asarray(densities)
            mesh.remove_vertices_by_mask(densities < np.quantile(densities, 0.05))
            p = np.asarray(mesh.vertices)
            t = np.asarray(mesh.triangles)
            yield ((f"Open3D Poisson d{depth} trim 5 %", score(p, t), t_o3d, completeness(p, t, truth_samples)))
        elif peer == "pymeshlab":
            t0 = time.perf_counter()
            ms = pymeshlab.MeshSet()
            ms.add_mesh(pymeshlab.Mesh(vertex_matrix=ss.positions, v_normals_matrix=normals))
            ms.generate_surface_reconstruction_screened_poisson(depth=depth, preclean=True)
            m = ms.current_mesh()
            t_ml = time.perf_counter() - t0 + t_normals
            p = m.vertex_matrix()
            t = m.face_matrix()
            yield ((f"pymeshlab screened Poisson d{depth}", score(p, t), t_ml, completeness(p, t, truth_samples)))
        else:
            raise ValueError(f"unknown peer {peer!r} (open3d, pymeshlab)")


def scale_child(n_points: int, fuse: bool) -> dict:
    """Run in a fresh process: mesh the n-point demo scan once, report seconds and peak GB."""
    import pickle

    # keyed on the demo's version: a changed theatre or scanner model must not reuse old scans
    cache = ROOT / "out" / "cache" / f"bench_fusion_sim_v{demo.DEMO_VERSION}_{n_points}.pkl"
    with open(cache, "rb") as f:
        scan_set = pickle.load(f).scan_set      # the cache holds the whole simulation
    # a fresh process loads the numba caches on first call: do that on a small scan first,
    # so the time is the meshing's
    mesh_scan_set(simulate_cached(WARMUP_POINTS).scan_set, fuse=fuse)
    t0 = time.perf_counter()
    c0 = time.process_time()
    positions, triangles, _ = mesh_scan_set(scan_set, fuse=fuse)
    seconds = time.perf_counter() - t0
    # CPU seconds of all threads: on the shared machine the wall time moves with the load
    # (the numba kernels run on both cores when they are free, the numpy passes on one)
    return {"seconds": seconds, "cpu_seconds": time.process_time() - c0, "peak_gb": peak_gb(),
            "triangles": int(len(triangles)), "load": os.getloadavg()[0]}


def simulate_cached(n_points: int):
    import pickle

    # keyed on the demo's version: a changed theatre or scanner model must not reuse old scans
    cache = ROOT / "out" / "cache" / f"bench_fusion_sim_v{demo.DEMO_VERSION}_{n_points}.pkl"
    if cache.is_file():
        with open(cache, "rb") as f:
            return pickle.load(f)
    t0 = time.perf_counter()
    sim = demo.simulate_demo(n_points)
    print(f"simulated {sim.scan_set.n_points:,} points in {time.perf_counter() - t0:.1f} s")
    cache.parent.mkdir(parents=True, exist_ok=True)
    with open(cache.with_suffix(".part"), "wb") as f:
        pickle.dump(sim, f, protocol=4)
    cache.with_suffix(".part").replace(cache)
    return sim


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=demo.DEFAULT_N_POINTS)
    parser.add_argument("--peers", action="store_true", help="screened Poisson side by side")
    parser.add_argument("--depth", type=int, default=None, help="Poisson octree depth (10 or 11 by size)")
    parser.add_argument("--simplify", action="store_true", help="also simplify to 10 %% and score")
    parser.add_argument("--scale", type=int, default=0, help="time and memory at this many points")
    parser.add_argument("--peers-only", action="store_true",
                        help="only the raw points and the Poisson peers (a 4 M run of everything "
                             "does not fit one ~10 minute hold of the shared machine's lock)")
    parser.add_argument("--peer-list", default="open3d,pymeshlab",
                        help="comma-separated peers to run, in order (default open3d,pymeshlab)")
    parser.add_argument("--no-ablations", action="store_true", help="skip the runs with parts off")
    parser.add_argument("--repeats", type=int, default=2,
                        help="--scale: runs of each, alternated, best kept (default 2)")
    parser.add_argument("--zipper-table", action="store_true",
                        help="the station-border options side by side on the bunny and the demo")
    parser.add_argument("--worst", type=int, default=0,
                        help="list the fused mesh's N worst triangles (dense probes) and exit "
                             "after the fused row")
    parser.add_argument("--options", default="{}",
                        help="fuse_scan_set keyword options as JSON, for --worst (e.g. "
                             "'{\"one_sided_borders\": true, \"zipper\": true}')")
    parser.add_argument("--child", nargs=2, metavar=("N", "FUSE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.child:
        print(json.dumps(scale_child(int(args.child[0]), args.child[1] == "1")))
        return 0
    if args.zipper_table:
        zipper_table(args.points)
        return 0
    if args.scale:
        sim = simulate_cached(args.scale)
        del sim
        # alternate the two, --repeats times each, and keep each one's best (the machine is shared)
        res = {}
        for fuse in (False, True) * args.repeats:
            out = subprocess.run([sys.executable, __file__, "--child", str(args.scale), "1" if fuse else "0"],
                                 capture_output=True, text=True, check=True)
            res.setdefault(fuse, []).append(json.loads(out.stdout.strip().splitlines()[-1]))
        for fuse, runs in res.items():
            best = min(r["seconds"] for r in runs)
            print(f"{'fused' if fuse else 'per-station (fuse=False)':<26} {best:6.1f} s (best of "
                  f"{len(runs)}; CPU {min(r['cpu_seconds'] for r in runs):.1f} s)  peak "
                  f"{max(r['peak_gb'] for r in runs):.2f} GB  {runs[0]['triangles']:,} triangles  "
                  f"load at the ends {', '.join(format(r['load'], '.1f') for r in runs)}")
        ratio = min(r["seconds"] for r in res[True]) / min(r["seconds"] for r in res[False])
        cpu_ratio = min(r["cpu_seconds"] for r in res[True]) / min(r["cpu_seconds"] for r in res[False])
        peak = max(r["peak_gb"] for r in res[True])
        print(f"fused / per-station time: {ratio:.2f} (goal <= 2; CPU seconds {cpu_ratio:.2f})   "
              f"fused peak {peak:.2f} GB (goal <= 10)")
        return 0

    site = demo.ground_truth()
    grid = build_grid(site.positions, site.triangles)
    sim = simulate_cached(args.points)
    ss = sim.scan_set
    print(f"demo scan: {ss.n_points:,} points, {len(ss.scans)} stations (machine shared, timings noisy)")

    def score(p, t):
        # the max of a mesh from fixed probes on its triangles (demo.dense_max_error), not
        # from the random samples: it no longer moves +-20 mm between runs
        return demo.score_mesh(p, t, site=site, grid=grid, dense_max=True)

    # completeness: share of the theatre's surface (uniform samples) within 2 cm of a mesh;
    # parts no station saw count against every mesh alike
    truth = sample_surface(site.positions, site.triangles, 200_000, seed=1)

    depth = args.depth or (10 if ss.n_points < 1_000_000 else 11)
    if args.peers_only:
        # the raw points' row is in every full run (scoring 4 M points takes minutes)
        for name, rep, seconds, comp in peers(sim, score, truth, depth, args.peer_list.split(",")):
            row(name, rep, seconds, f"complete {100 * comp:.1f} %")
        print(f"peak memory {peak_gb():.2f} GB")
        return 0
    fuse_options = json.loads(args.options)
    if args.worst:
        # the diagnosis alone: the fused mesh, its scores and its worst triangles
        t0 = time.perf_counter()
        p1, t1, b1, report = fuse_scan_set(ss, **fuse_options)
        t_fused = time.perf_counter() - t0
        fused = score(p1, t1)
        dl1 = double_layer_fraction(p1, t1, noise_thickness(sim, p1, t1, b1))
        row(f"fused mesh {fuse_options or '(default)'}", fused, t_fused,
            f"double layer {100 * dl1:.2f} %  complete {100 * completeness(p1, t1, truth):.1f} %")
        dm = demo.dense_max_error(p1, t1, grid=grid, floor=0.04)
        print(f"  max {1000 * dm.max_m:.1f} mm (at most {1000 * dm.bound_m:.1f}); triangles over 50 mm: "
              f"{int((dm.errors > 0.05).sum())}, over 40 mm: {int((dm.errors > 0.04).sum())}")
        for line in worst_triangles(sim, p1, t1, b1, report, dm, grid, args.worst):
            print("  " + line)
        return 0
    raw = score(ss.positions, np.zeros((0, 3), int))
    row("raw points", raw)
    # warm-up (numba cache load, first-call compiles) on a small scan, so the timed runs below
    # are each one call on the real one
    small = simulate_cached(WARMUP_POINTS).scan_set
    mesh_scan_set(small, fuse=False)
    fuse_scan_set(small)
    t0 = time.perf_counter()
    p0, t0_, b0 = mesh_scan_set(ss, fuse=False)
    t_plain = time.perf_counter() - t0
    t0 = time.perf_counter()
    p1, t1, b1, report = fuse_scan_set(ss)
    t_fused = time.perf_counter() - t0
    plain = score(p0, t0_)
    fused = score(p1, t1)
    dl0 = double_layer_fraction(p0, t0_, noise_thickness(sim, p0, t0_, b0))
    dl1 = double_layer_fraction(p1, t1, noise_thickness(sim, p1, t1, b1))
    row("per-station mesh (fuse=False)", plain, t_plain,
        f"double layer {100 * dl0:.2f} %  complete {100 * completeness(p0, t0_, truth):.1f} %")
    row("fused mesh (default)", fused, t_fused,
        f"double layer {100 * dl1:.2f} %  complete {100 * completeness(p1, t1, truth):.1f} %")
    dm = demo.dense_max_error(p1, t1, grid=grid, floor=0.04)
    print(f"  fused max (dense probes) {1000 * dm.max_m:.1f} mm, at most {1000 * dm.bound_m:.1f} mm "
          f"anywhere; triangles over 50 mm: {int((dm.errors > 0.05).sum())}, over 40 mm: "
          f"{int((dm.errors > 0.04).sum())}; worst at {np.round(p1[t1[dm.triangle]].mean(0), 2)}")
    print(f"  fusion: {report.n_denoised:,} points denoised, {report.n_jump_triangles:,} depth-jump "
          f"triangles dropped, {report.n_redundant_triangles:,} redundant triangles dropped, "
          f"{report.n_averaged:,} points averaged, {report.n_holes_closed:,} holes closed")
    ablations = (("  without averaging", {"average": False}),
                 ("  without overlap removal", {"remove_overlap": False}),
                 ("  without denoising", {"denoise": False}),
                 ("  without hole closing", {"close_holes": 0}))
    for name, opts in () if args.no_ablations else ablations:
        p, t, b, _ = fuse_scan_set(ss, **opts)
        dl = double_layer_fraction(p, t, noise_thickness(sim, p, t, b), n_samples=100_000)
        row(name, score(p, t), None, f"double layer {100 * dl:.2f} %")

    goals = [("RMS <= 0.6 x raw points", fused.rms_mm <= 0.6 * raw.rms_mm,
              f"{fused.rms_mm:.2f} vs {0.6 * raw.rms_mm:.2f} mm"),
             ("p95 <= raw points'", fused.p95_mm <= raw.p95_mm, f"{fused.p95_mm:.2f} vs {raw.p95_mm:.2f} mm"),
             ("max < 50 mm (dense probes)", fused.max_mm < 50.0, f"{fused.max_mm:.1f} mm"),
             ("double layer < 1 %", dl1 < 0.01, f"{100 * dl1:.2f} %")]

    if args.simplify:
        from addon.core.simplify import simplify

        t0 = time.perf_counter()
        ps, ts = simplify(p1, t1, target_ratio=0.1, method="quadric")[:2]
        t_s = time.perf_counter() - t0
        simp = score(ps, ts)
        row("fused, simplified to 10 %", simp, t_s)
        goals.append(("simplified RMS <= raw points'", simp.rms_mm <= raw.rms_mm,
                      f"{simp.rms_mm:.2f} vs {raw.rms_mm:.2f} mm"))

    if args.peers:
        for name, rep, seconds, comp in peers(sim, score, truth, depth, args.peer_list.split(",")):
            row(name, rep, seconds, f"complete {100 * comp:.1f} %")
            sys.stdout.flush()
            if "trim" not in name:
                goals.append((f"RMS <= {name}", fused.rms_mm <= rep.rms_mm, f"{fused.rms_mm:.2f} vs {rep.rms_mm:.2f} mm"))
                goals.append((f"time <= {name}", t_fused <= seconds, f"{t_fused:.1f} vs {seconds:.1f} s "
                              f"(ratio {t_fused / seconds:.2f})"))
    print(f"peak memory {peak_gb():.2f} GB")
    print("goals:")
    for name, ok, detail in goals:
        print(f"  [{'met' if ok else 'NOT met'}] {name}: {detail}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
