"""Benchmark: station registration (issue 15) with Open3D's registration side by side.

Run as a plain script (never in CI; heavy, so under the shared lock)::

    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_register.py [--only theatre,bunny,icp]

Goals, each printed with PASS/FAIL:

1. **theatre**: the demo theatre (``--theatre-points``, two stations) with the second station's
   pose perturbed by up to 2 m, 10 degrees about z and 2 degrees of tilt (``--trials`` random
   draws): ``register_stations(method="markers+icp")`` recovers it within 2 mm and 0.01 degrees
   of the truth. Peer: Open3D point-to-plane ``registration_icp`` from the perturbed pose (no
   targets, as Open3D has none) and from our target-only start, same distance and iterations.
2. **bunny**: the ten Stanford bunny range scans with their ``bun.conf`` poses perturbed by up
   to 5 mm and 3 degrees: after ``register_stations(method="icp")`` the median nearest-neighbour
   distance between overlapping scans is no worse than with the published poses, in every
   trial, with at least as many overlapping pairs. Peer: Open3D's multiway registration
   (pairwise point-to-plane ICP + ``global_optimization``, the Open3D tutorial's recipe) on the
   same perturbed scans.

   The measure (:func:`tests.registration.overlap_nn`): for each ordered pair of scans (a, b),
   the points of a whose nearest point of b lies within 1 mm and whose normals (oriented
   towards each scan's sensor, along its local +z) agree within 45 degrees; the pair overlaps
   when at least 10 % of a's points qualify, and its value is their median distance. The goal
   compares the median over the overlapping pairs. A wider reach (the first version used 2 mm
   and no normals: 0.405 mm for the published poses, pairs 0.31-0.79 mm) counts the rim of each
   overlap and the far side of thin parts, which measure where scans end, not how well they
   agree. With 1 mm and oriented normals the published poses give 0.362 mm (pairs
   0.307-0.489 mm). The issue's 0.23-0.34 mm is not reproducible as a median of point
   distances: two independent samplings of one surface on the scans' 0.56 x 0.82 mm grid are
   about 0.27-0.3 mm apart however well they are aligned (even a 0.5 mm reach gives pair
   medians of 0.29-0.35 mm); the figure most likely came from another statistic.
3. **icp**: point-to-plane ICP on 1 M + 1 M points (the theatre's two stations, the second
   moved by a few centimetres and half a degree): ``icp_point_to_plane`` against Open3D's
   ``registration_icp`` with the same correspondence distance and iteration count. Goal: our time
   no more than Open3D's and a final RMS (Open3D's ``evaluate_registration`` on both results) no
   worse. Normals are estimated beforehand for both (timed separately).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core import demo, register, rotation, spatial_grid  # noqa: E402
from addon.core.scanset import transform_points  # noqa: E402
from tests.registration import (moved_station, overlap_nn, perturb_stations, perturbation,  # noqa: E402
                                range_scan_view_axes)

SHARED_DATA = Path(os.environ.get("SCANREEL_SHARED_DATA", ROOT.parent / "shared" / "data"))
BUNNY = SHARED_DATA / "stanford-bunny-range" / "bun.conf"


def o3d_cloud(points, normals=None):
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, np.float64))
    return cloud


def o3d_icp(source, target, init, max_distance, iterations):
    import open3d as o3d

    reg = o3d.pipelines.registration
    return reg.registration_icp(source, target, max_distance, init, reg.TransformationEstimationPointToPlane(),
                                reg.ICPConvergenceCriteria(max_iteration=iterations))


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


# ---------------------------------------------------------------------------------------------


def bench_theatre(args, sim):
    s = sim.scan_set
    truth = s.scans[1].pose
    print(f"\n== 1. theatre: {s.n_points} points, station 2 perturbed by up to 2 m, 10 deg about z, 2 deg tilt")
    rng = np.random.default_rng(args.seed)
    worst = (0.0, 0.0)
    for trial in range(args.trials):
        delta = perturbation(rng, rng.uniform(1.0, 2.0), rng.uniform(-10, 10), rng.uniform(1.0, 2.0),
                             s.scans[1].origin)
        moved = moved_station(s, 1, delta)
        t = time.perf_counter()
        registered, report = register.register_stations(moved, "markers+icp")
        t_ours = time.perf_counter() - t
        dt, dr = register.pose_difference(truth, registered.scans[1].pose)
        markers_only, _ = register.register_stations(moved, "markers")
        mt, mr = register.pose_difference(truth, markers_only.scans[1].pose)
        worst = (max(worst[0], dt), max(worst[1], dr))
        icp_pair = [p for p in report.pairs if p.kind == "icp"][0]
        line = (f"  trial {trial}: ours {t_ours:6.1f} s  error {dt * 1000:6.3f} mm {dr:7.4f} deg  "
                f"(targets alone {mt * 1000:6.2f} mm {mr:6.4f} deg; ICP within {icp_pair.max_distance * 1000:.0f} mm, "
                f"plane RMS {icp_pair.plane_rms_before * 1000:.2f} -> {icp_pair.plane_rms_after * 1000:.2f} mm)")
        if args.peer:
            # Open3D from the perturbed pose and from our target-only start, on the same samples.
            a = s.positions[s.scans[0].slice]
            b = moved.positions[moved.scans[1].slice]
            target = o3d_cloud(a)
            import open3d as o3d

            target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.3, max_nn=16))
            source = o3d_cloud(b)
            d = icp_pair.max_distance
            for label, init in (("from the perturbed pose", np.eye(4)),
                                ("from our target start", markers_only.scans[1].pose @ register.invert_pose(moved.scans[1].pose))):
                t = time.perf_counter()
                result = o3d_icp(source, target, init, d, args.iterations)
                t_peer = time.perf_counter() - t
                found = result.transformation @ moved.scans[1].pose
                pt, pr = register.pose_difference(truth, found)
                line += f"\n      Open3D {label}: {t_peer:5.1f} s  error {pt * 1000:8.2f} mm {pr:7.4f} deg"
        print(line, flush=True)
    ok = worst[0] <= 0.002 and worst[1] <= 0.01
    print(f"  goal: within 2 mm and 0.01 deg: worst {worst[0] * 1000:.3f} mm {worst[1]:.4f} deg  {verdict(ok)}")
    return ok


def o3d_multiway(scan_set, max_distance, iterations):
    """Open3D's multiway registration recipe; returns the per-scan correction poses."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    clouds = []
    for sc in scan_set.scans:
        cloud = o3d_cloud(scan_set.positions[sc.slice])
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=max_distance * 2, max_nn=16))
        clouds.append(cloud)
    graph = reg.PoseGraph()
    odometry = np.eye(4)
    graph.nodes.append(reg.PoseGraphNode(odometry))
    n = len(clouds)
    for i in range(n):
        for j in range(i + 1, n):
            fine = reg.registration_icp(clouds[i], clouds[j], max_distance, np.eye(4),
                                        reg.TransformationEstimationPointToPlane(),
                                        reg.ICPConvergenceCriteria(max_iteration=iterations))
            if fine.fitness < 0.05 and j != i + 1:
                continue
            info = reg.get_information_matrix_from_point_clouds(clouds[i], clouds[j], max_distance,
                                                                fine.transformation)
            if j == i + 1:
                odometry = fine.transformation @ odometry
                graph.nodes.append(reg.PoseGraphNode(np.linalg.inv(odometry)))
                graph.edges.append(reg.PoseGraphEdge(i, j, fine.transformation, info, uncertain=False))
            else:
                graph.edges.append(reg.PoseGraphEdge(i, j, fine.transformation, info, uncertain=True))
    option = reg.GlobalOptimizationOption(max_correspondence_distance=max_distance, edge_prune_threshold=0.25,
                                          reference_node=0)
    reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                            reg.GlobalOptimizationConvergenceCriteria(), option)
    return [np.asarray(node.pose) for node in graph.nodes]


def bunny_measure(scan_set):
    """:func:`tests.registration.overlap_nn` with each range scan's normals facing its sensor."""
    return overlap_nn(scan_set, view_axes=range_scan_view_axes(scan_set))


def bench_bunny(args):
    from addon.formats.ply import read_conf

    published = read_conf(BUNNY)
    print(f"\n== 2. bunny: {len(published.scans)} range scans, {published.n_points} points, poses perturbed "
          f"by up to 5 mm and 3 deg")
    theirs = bunny_measure(published)
    print(f"  measure: per ordered pair of scans, median distance to the other scan's nearest point over the "
          f"points with one within 1 mm whose oriented normals agree within 45 deg; pairs with >= 10 % such "
          f"points overlap; the goal compares the median over pairs")
    print(f"  published bun.conf: {len(theirs)} overlapping ordered pairs, median NN {np.median(theirs) * 1000:.3f} mm "
          f"(pairs {theirs.min() * 1000:.3f}-{theirs.max() * 1000:.3f})")
    rng = np.random.default_rng(args.seed)
    ok = True
    for trial in range(args.trials):
        perturbed = perturb_stations(published, rng, 0.005, 3.0)
        before = bunny_measure(perturbed)
        t = time.perf_counter()
        registered, report = register.register_stations(perturbed, "icp", initial_error=0.02)
        t_ours = time.perf_counter() - t
        ours = bunny_measure(registered)
        errors = [register.pose_difference(a.pose, b.pose) for a, b in zip(published.scans, registered.scans)]
        before_text = (f"{np.median(before) * 1000:.3f} mm ({len(before)} pairs)" if len(before)
                       else "no pair overlaps")
        line = (f"  trial {trial}: perturbed median NN {before_text}; "
                f"ours {t_ours:.1f} s -> {np.median(ours) * 1000:.3f} mm ({len(ours)} pairs, "
                f"{ours.min() * 1000:.3f}-{ours.max() * 1000:.3f}); "
                f"{sum(p.kind == 'icp' for p in report.pairs)} ICP pairs; "
                f"pose vs bun.conf up to {max(e[0] for e in errors) * 1000:.2f} mm {max(e[1] for e in errors):.3f} deg")
        good = np.median(ours) <= np.median(theirs) and len(ours) >= len(theirs)
        line += f"  {verdict(good)}"
        ok &= bool(good)
        if args.peer:
            d = [p.max_distance for p in report.pairs if p.kind == "icp"][0]
            t = time.perf_counter()
            corrections = o3d_multiway(perturbed, 4 * d, args.iterations)
            t_peer = time.perf_counter() - t
            peer_set = perturbed
            for k, pose in enumerate(corrections):
                peer_set = moved_station(peer_set, k, pose)
            peer = bunny_measure(peer_set)
            line += (f"\n      Open3D multiway (ICP within {4 * d * 1000:.1f} mm): {t_peer:.1f} s -> "
                     f"{np.median(peer) * 1000:.3f} mm ({len(peer)} pairs"
                     + (f", {peer.min() * 1000:.3f}-{peer.max() * 1000:.3f}" if len(peer) else "")
                     + f"); time ratio ours/Open3D {t_ours / t_peer:.2f}")
        print(line, flush=True)
    print(f"  goal: median NN no worse than published ({np.median(theirs) * 1000:.3f} mm) and as many overlapping "
          f"pairs, every trial  {verdict(ok)}")
    return ok


def bench_icp(args, sim):
    import open3d as o3d

    s = sim.scan_set
    a = s.positions[s.scans[0].slice]
    b_true = s.positions[s.scans[1].slice]
    rng = np.random.default_rng(args.seed + 1)
    delta = perturbation(rng, 0.03, 0.5, 0.2, s.scans[1].origin)
    b = transform_points(delta, b_true)
    d = args.icp_distance
    print(f"\n== 3. point-to-plane ICP, {len(b)} + {len(a)} points, max distance {d} m, {args.iterations} iterations "
          f"(station 2 moved {np.linalg.norm(delta[:3, 3]) * 1000:.0f} mm, "
          f"{math.degrees(rotation.rotation_angle(delta[:3, :3])):.2f} deg)")
    radius = 0.3
    t = time.perf_counter()
    index = spatial_grid.build_point_index(a, radius)
    normals, _ = spatial_grid.estimate_normals(index, k=16, radius=radius)
    t_normals = time.perf_counter() - t
    target = o3d_cloud(a)
    t = time.perf_counter()
    target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=16))
    t_peer_normals = time.perf_counter() - t
    print(f"  normals (k=16 within {radius} m): ours {t_normals:.2f} s, Open3D {t_peer_normals:.2f} s")
    source = o3d_cloud(b)
    rows = []
    for label, robust, trim in (("ours, plain least squares", False, 0.0), ("ours, Tukey + 10 % trim", True, 0.1)):
        t = time.perf_counter()
        icp_index = spatial_grid.build_point_index(a, d)
        result = register.icp_point_to_plane(b, icp_index, normals, max_distance=d, iterations=args.iterations,
                                             robust=robust, trim=trim)
        rows.append((label, time.perf_counter() - t, result.pose, result.iterations))
    t = time.perf_counter()
    peer = o3d_icp(source, o3d_cloud(a, normals), np.eye(4), d, args.iterations)
    rows.append(("Open3D registration_icp", time.perf_counter() - t, np.asarray(peer.transformation), None))
    truth = register.invert_pose(delta)
    reference = o3d_cloud(a, normals)
    stats = {}
    for label, seconds, pose, steps in rows:
        ev = o3d.pipelines.registration.evaluate_registration(source, reference, d, pose)
        pt, pr = register.pose_difference(truth, pose)
        stats[label] = (seconds, ev.inlier_rmse)
        print(f"  {label:28s} {seconds:6.2f} s  RMS {ev.inlier_rmse * 1000:.3f} mm  fitness {ev.fitness:.4f}  "
              f"error {pt * 1000:.3f} mm {pr:.4f} deg" + (f"  ({steps} steps)" if steps else ""))
    peer_t, peer_rms = stats["Open3D registration_icp"]
    ok = False
    for label in ("ours, plain least squares", "ours, Tukey + 10 % trim"):
        t_ours, rms = stats[label]
        good = t_ours <= peer_t and rms <= peer_rms * 1.0001
        print(f"  {label}: time ratio ours/Open3D {t_ours / peer_t:.2f}, RMS ratio {rms / peer_rms:.4f}  {verdict(good)}")
        ok |= good
    return ok


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="theatre,bunny,icp")
    parser.add_argument("--theatre-points", type=int, default=2_100_000,
                        help="grid cells over both stations (about 1 M points each)")
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--icp-distance", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=15)
    parser.add_argument("--no-peer", dest="peer", action="store_false")
    args = parser.parse_args(argv)
    parts = args.only.split(",")
    print("machine: shared and noisy (other engineers' jobs run alongside); timings side by side in one run")
    # Warm up the numba kernels so the timed runs measure the work only.
    warm = np.random.default_rng(0).random((1000, 3))
    index = spatial_grid.build_point_index(warm, 0.1)
    spatial_grid.nearest_points(index, warm, 0.1)
    warm_normals, _ = spatial_grid.estimate_normals(index)
    for robust in (False, True):
        register.icp_point_to_plane(warm, index, warm_normals, max_distance=0.1, iterations=2, robust=robust)
    results = {}
    sim = None
    if "theatre" in parts or "icp" in parts:
        t = time.perf_counter()
        sim = demo.simulate_demo(args.theatre_points)
        print(f"theatre simulated: {sim.scan_set.n_points} points in {time.perf_counter() - t:.1f} s")
    if "theatre" in parts:
        results["theatre"] = bench_theatre(args, sim)
    if "bunny" in parts:
        results["bunny"] = bench_bunny(args)
    if "icp" in parts:
        results["icp"] = bench_icp(args, sim)
    print("\nsummary: " + ", ".join(f"{k} {verdict(v)}" for k, v in results.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
