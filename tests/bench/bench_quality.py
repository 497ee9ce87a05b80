"""Benchmark: quality at every reduction (issue 18 item 3) on the demo theatre, against its truth.

Run as a plain script (never in CI; the 20 k case is the CI test
``tests/core/test_simplify_quality.py``)::

    .venv/bin/python tests/bench/bench_quality.py                     # 20 k and 300 k cells
    .venv/bin/python tests/bench/bench_quality.py --points 20000 --before --worst 10
    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_quality.py --points 4000000

The chain is the README's: the demo scan (:func:`addon.core.demo.simulate_demo`, ``N`` grid
cells over the two stations) -> :func:`addon.core.scanmesh.mesh_scan_set` (fused, the default)
-> quadric :func:`addon.core.simplify.simplify` to each ratio -> :func:`addon.core.demo.score_mesh`
(distance of the mesh's vertices and area-weighted surface samples to the theatre, mm). Printed
per ratio: faces, parts, seconds, mean / RMS / p95 / max, the RMS over the unsimplified mesh's
(goal: at most 3x at 1 %), and the completeness (share of uniform samples of the theatre within
2 cm and 10 cm of the mesh: the parts no station saw count against every mesh alike, and a mesh
that drops parts shows it here, since the RMS is one-sided). ``--before`` runs the rules of
before this benchmark (no part dropped, the full border weight at every ratio) side by side;
``--worst K`` lists the K faces of the 1 % result with the largest squared error (area x mean
squared distance of 50 samples): where they are, their size, and whether their corners lie on
the result's and the input's borders. The meshes are cached in ``out/cache`` (``--fresh``
remeshes: the cache does not know when the mesher changed).

Notes (shared 2-core machine, load 6-9 from other work; seconds are wall, not comparable):

* Before (0a36b10), x the unsimplified RMS, quadric: 20 k (26.0 k faces, 23.0 mm): 10 % 1.14x,
  1 % **31.7x** (729 mm; the result stalled at 314 faces for a target of 260). 300 k (444 k
  faces, 3.73 mm): 10 % 1.27x, 1 % 4.05x (15.1 mm). 4 M (6.19 M faces, 3.30 mm): 1 % 3.43 mm,
  1.04x -- the issue's 444 mm at 4 M (and 295 mm at 12 M) came from an earlier mesher and
  simplifier and does not reproduce on the fused mesh (285 s and 1.8 GB peak for the 1 % run).
* Cause at 20 k, from ``--worst``: the mesh has 227 edge-connected parts and 204 of them are
  under half a face of the 1 % result (3.8 % of the area). The simplifier never deletes a
  part's last face, so the specks kept 1-2 faces each (163 parts left, 726 border edges in 314
  faces), and the walls were left with faces of 10-47 m2, all three corners on borders, 1-3 m
  off any surface, spanning the proscenium opening (piece of 4.6 k vertices at y = 7.5): the 10
  worst faces carried 86 % of the squared error. No face spanned two parts. Tried on the same
  mesh, none near the bound: span weight 16 / 256 (30.6x / 24.7x), max_flip_angle 45 (21.8x),
  turn_penalty 20 (31.8x), keep_boundary=False (20.2x), close_holes=0 (21.7x).
* Dropping the parts under ``small_part_factor`` of a mean result face first (a script over
  edge-connected parts, before the option): 0.5 -> 3.72x (204 parts, 3.8 % of the area), 1 ->
  3.94x, 2 -> 3.61x, 4 -> 3.78x; 300 k: 0.25 -> 2.67x (1.3 % of the area), 0.5 -> 2.57x, 1 ->
  2.38x. Parts joined through shared vertices as well (81 parts at 20 k) dropped too few:
  9.4x. Then the border planes: after the drop all 259 faces at 20 k touch a border, the
  error is spread over the curved vault and walls; border weight at 1 % (20 k / 300 k): 3 ->
  3.72x / 2.50x, 1 -> 2.56x / 1.78x, 0.5 -> - / 1.59x, 0.3 -> 2.22x / -, 10 -> 5.91x / -; at
  10 % (20 k) 3 -> 1.16x, 1 -> 1.22x, 0.5 -> 1.18x. Hence ``boundary_weight`` 3 down to
  ``boundary_ratio`` = 10 % and ``sqrt(ratio / 0.1)`` times it below (0.95 at 1 %).
* Completeness (2 cm / 10 cm) at 20 k: unsimplified 21.2 / 30.5 %; 10 % before 20.5 / 30.2,
  now 20.3 / 29.4 % (147 of 227 parts dropped); 1 % before 1.7 / 5.1 % (its faces float in the
  air), now 10.6 / 21.8 % (23 parts left).
* After (the defaults now): 20 k 10 % 1.16x, 5 % 1.29x, 2 % 1.87x, 1 % **2.63x** (60.5 mm);
  300 k 10 % 1.29x (4.8 mm), 1 % **1.86x** (6.9 mm); 4 M 1 % 3.39 mm, **1.03x** (61,976
  faces, 285 s under load 8-9). The 2 M torus of ``bench_simplify.py`` is closed (no border
  planes, one part, and that benchmark passes ``close_holes=0``): its results are unchanged
  (bit-identical on a 300 x 300 torus at 10 % and 1 %). Bunny (``close_holes=0``): 10 %
  identical, 1 % RMS 1.8176e-3 -> 1.8117e-3, Hausdorff 1.26e-2 -> 1.52e-2.
* Rerun on f1d5aed (main with this and the fusion's range-outlier change 0f810f5, so the meshes
  differ slightly), ``--before``, x the unsimplified RMS (completeness 2 cm / 10 cm): 20 k
  (25,970 faces, 226 parts, 23.14 mm): 10 % before 1.13x, now 1.17x; 1 % before **29.6x**
  (308 faces, 1.7 / 5.1 %), now **2.69x** (260 faces, 23 parts, 10.6 / 21.8 %). 300 k (442,897
  faces, 1,815 parts, 3.68 mm): 10 % 1.27x -> 1.26x (34.3 / 41.1 -> 34.0 / 39.9 %); 1 %
  **3.51x -> 1.91x** (7.03 mm; 28.5 / 38.9 -> 31.6 / 36.9 %, 1,815 -> 111 parts).
* Cost of the drop: the part labels (one counting sort and a union-find over the edges, no
  global sort) 0.06 s CPU at 444 k faces, the whole drop 0.3 s with numpy areas, which made a
  (m, 3, 3) corner array, so the areas are summed in a kernel now; about 40 bytes per face
  held while it runs, freed before the passes and the heap. 4 M at 10 % was not measured
  (the run was cut off by its time limit on the loaded machine).
* The per-station mesh (``mesh_scan_set(..., fuse=False)``, not this benchmark's chain) at
  300 k: 538.6 k faces, 9.43 mm; 10 % 1.06x before and now, 1 % 1.57x -> 1.41x.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from addon.core import demo  # noqa: E402
from addon.core.distance import point_distances, sample_surface  # noqa: E402
from addon.core.scanmesh import mesh_scan_set  # noqa: E402
from addon.core.simplify import SimplifyOptions, simplify  # noqa: E402
from addon.core.simplify.prepare import _face_parts  # noqa: E402
from addon.core.spatial_grid import build_grid  # noqa: E402

#: the rules before this benchmark: every part kept, the full border weight at every ratio
BEFORE = SimplifyOptions(small_part_factor=0.0, boundary_ratio=0.0)


def demo_mesh(n_points: int, fresh: bool = False):
    """The fused demo mesh of ``n_points`` cells, cached in out/cache."""
    cache = ROOT / "out" / "cache" / f"bench_quality_mesh_{n_points}.npz"
    if cache.is_file() and not fresh:
        data = np.load(cache)
        return data["positions"], data["triangles"]
    t0 = time.perf_counter()
    sim = demo.simulate_demo(n_points)
    positions, triangles, _ = mesh_scan_set(sim.scan_set)
    print(f"meshed {sim.scan_set.n_points:,} points into {len(triangles):,} faces in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    cache.parent.mkdir(parents=True, exist_ok=True)
    part = cache.with_suffix(".part.npz")
    np.savez(part, positions=positions, triangles=triangles)
    part.replace(cache)
    return positions, triangles


def n_parts(triangles, n):
    return len(np.unique(_face_parts(np.ascontiguousarray(triangles, np.int32), n)))


def on_border(triangles, n):
    """(n,) bool: vertices on an edge with one face."""
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                triangles[:, [2, 0]]]), axis=1).astype(np.int64)
    keys, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    out = np.zeros(n, bool)
    single = keys[counts == 1]
    out[single // n] = True
    out[single % n] = True
    return out


def worst_faces(positions, triangles, birth, in_border, grid, k, samples=50, seed=0):
    """Print the ``k`` faces with the largest area x mean squared distance to the truth."""
    rng = np.random.default_rng(seed)
    u = rng.random((len(triangles), samples, 2))
    flip = u.sum(-1) > 1.0
    u[flip] = 1.0 - u[flip]
    a, b, c = (positions[triangles[:, i]] for i in range(3))
    pts = a[:, None] + u[..., :1] * (b - a)[:, None] + u[..., 1:] * (c - a)[:, None]
    d2 = point_distances(pts.reshape(-1, 3), grid=grid).reshape(len(triangles), samples) ** 2
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    err = area * d2.mean(axis=1)
    order = np.argsort(err)[::-1]
    share = np.cumsum(err[order]) / max(err.sum(), 1e-300)
    out_border = on_border(triangles, len(positions))
    longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                      np.linalg.norm(a - c, axis=1)], axis=0)
    print(f"  worst {k}: {100 * share[min(k, len(share)) - 1]:.1f} % of the squared error")
    for f in order[:k]:
        tri = triangles[f]
        print(f"    face {f}: centre {np.round(positions[tri].mean(0), 1)} m, area {area[f]:.2f} m2, "
              f"longest edge {longest[f]:.2f} m, RMS {1000 * np.sqrt(d2[f].mean()):.0f} mm, "
              f"max {1000 * np.sqrt(d2[f].max()):.0f} mm, corners on the result's border "
              f"{int(out_border[tri].sum())}/3, on the input's {int(in_border[birth[tri]].sum())}/3")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", default="20000,300000", help="comma-separated demo sizes")
    parser.add_argument("--ratios", default="0.1,0.01", help="comma-separated target ratios")
    parser.add_argument("--before", action="store_true",
                        help="also run the rules of before (every part kept, full border weight)")
    parser.add_argument("--worst", type=int, default=0,
                        help="list this many worst faces of the smallest ratio's result")
    parser.add_argument("--fresh", action="store_true", help="remesh instead of the cached mesh")
    args = parser.parse_args(argv)
    site = demo.ground_truth()
    grid = build_grid(site.positions, site.triangles)
    truth = sample_surface(site.positions, site.triangles, 200_000, seed=1)

    def complete(p, t):
        d = point_distances(truth, grid=build_grid(p, t))
        return f"complete {100 * (d <= 0.02).mean():.1f} % / {100 * (d <= 0.1).mean():.1f} %"

    ratios = [float(r) for r in args.ratios.split(",")]
    for n_points in (int(x) for x in args.points.split(",")):
        P, T = demo_mesh(n_points, args.fresh)
        full = demo.score_mesh(P, T, site=site, grid=grid)
        print(f"\n{n_points:,} cells, {len(T):,} faces, {n_parts(T, len(P)):,} parts: {full}, "
              f"{complete(P, T)} (2 cm / 10 cm)", flush=True)
        in_border = on_border(T, len(P))
        runs = [("now", None)] + ([("before", BEFORE)] if args.before else [])
        for ratio in ratios:
            for name, options in runs:
                t0 = time.perf_counter()
                p, t, birth = simplify(P, T, target_ratio=ratio, options=options)
                seconds = time.perf_counter() - t0
                rep = demo.score_mesh(p, t, site=site, grid=grid)
                print(f"  {100 * ratio:g} % {name:6s}: {len(t):,} faces, {n_parts(t, len(p)):,} "
                      f"parts, {seconds:.1f} s, {rep}, RMS x{rep.rms_mm / full.rms_mm:.2f}, "
                      f"{complete(p, t)}", flush=True)
                if args.worst and ratio == min(ratios):
                    worst_faces(p, t, birth, in_border, grid, args.worst)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
