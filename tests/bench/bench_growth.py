"""Growth of time and peak memory with the number of points: read, mesh, simplify (issue 18 item 7).

In memory (one process per size): the demo theatre as a PTX file (generated into ``--cache`` first,
not timed) is read (:func:`addon.formats.read`), meshed (:func:`addon.core.scanmesh.mesh_scan_set`,
fusion included) and simplified to ``--ratio`` (:func:`addon.core.simplify.simplify`). Each stage's
peak resident memory is the process's own (``/proc/self/clear_refs`` resets the high-water mark
before it, so the peak counts what earlier stages still hold, as a user's session would).

Tiled (``--tiled``): ``python -m addon.formats.tiled FILE.ptx OUT.ply`` under ``/usr/bin/time -v``:
the same PTX file streamed into tiles (never read whole), meshed and simplified tile by tile and
stitched; its wall time and peak RSS are the whole command's, the reading included. With
``--tiled-from demo`` the input is ``demo:N``, streamed from the simulator (the simulation is
then in the time).

Every run takes ``/tmp/heavy.lock`` (shared machine; ``--no-lock`` when the whole benchmark runs
under ``flock``) and gets ``--timeout`` seconds; the PTX files are generated niced, outside it. The log-log
plot is written as SVG (no matplotlib here): three panels, wall seconds, CPU seconds (the
process's, all threads: on a shared machine the wall time follows the load, the CPU time much
less) and peak memory, each with the fitted exponents (slope of log y against log points, least
squares) in its legend; they are printed too.

    .venv/bin/python tests/bench/bench_growth.py --sizes 1,4,12 --tiled 4,12 --out growth.svg

One size per call, each a short hold of the lock, all in one JSON and one plot (``--append``);
a size too long for one hold runs as ``--stages read,mesh`` (the mesh is kept in ``--cache``)
and then ``--stages simplify``; a point measured elsewhere (the 100 M-point tiled command under
``/usr/bin/time -v``: points, wall seconds, peak RSS in bytes, stage, CPU seconds) is added
with ``--add-point`` and drawn hollow:

    B="tests/bench/bench_growth.py --append /tmp/growth.json --out tests/bench/results/growth.svg"
    .venv/bin/python $B --sizes 1
    .venv/bin/python $B --sizes 12 --stages read,mesh
    .venv/bin/python $B --sizes 12 --stages simplify
    .venv/bin/python $B --sizes= --tiled 4 --tile-size 2 --margin 0.5
    .venv/bin/python $B --sizes= --add-point 100219341,SECONDS,PEAK_BYTES,tiled,CPU_SECONDS

Notes (2026-12-17, shared 2-core machine, load about 9; ratio 0.1, tiles 6 m, margin 1 m, 20 tiles):

=========  ==========  ============  ============  ==============  ==================
points     read        mesh          simplify      in memory sum   tiled command
=========  ==========  ============  ============  ==============  ==================
286,861    1.7 s 196   13.0 s 537    12.7 s 499    27 s, 537 MiB   51.3 s, 284 MiB
954,650    15.0 s 281  55.1 s 1,476  47.5 s 829    118 s, 1.5 GB   189.7 s, 567 MiB
=========  ==========  ============  ============  ==============  ==================

(MiB: the stage's peak RSS.) Fitted over these two sizes: read time ~ n^1.79 (the 1 M read was
slowed by the load), mesh ~ n^1.20, simplify ~ n^1.09, tiled ~ n^1.09; tiled peak memory ~ n^0.57.
The 4 M in-memory run did not finish inside its 280 s limit on the loaded machine and the heavy
lock's queue left no turn for 4, 12, 40 or 100 M. Extrapolating the tiled exponent from 1 M gives
about 190 s x 100^1.09 = 8 h for 100 M points here: not measured, and too slow; the per-tile cost
(fusion and a Simplifier per tile) is the first thing to profile.

Notes (2026-12-17, later; load 9-11 on 2 cores all along, so wall times are 3-10x the CPU
times and only the CPU seconds, all threads, compare; 10 %, 6 m tiles, 1 m margin, tiled input
the same PTX file, streamed, with the global final pass):

=========  =======================================  ===============================
points     in memory: read / mesh / simplify CPU s  tiled command: CPU s, peak RSS
=========  =======================================  ===============================
95,973     0.9 / 2.5 / 3.0 (peak 246 MiB)           9.8 s, 196 MiB (24 tiles)
286,861    1.1 / 6.1 / 6.0 (peak 383 MiB)           25.1 s, 239 MiB (24 tiles)
954,650    1.6 / 21.5 / 34.1 (peak 893 MiB; wall    not measured (the heavy lock's
           3.9 / 53.3 / 60.9 s, under the lock)      queue)
=========  =======================================  ===============================

CPU exponents 0.1 -> 1 M: mesh ~ n^0.94, simplify ~ n^1.06, read ~ n^0.25 (a fixed cost of
about 0.8 s, the numba cache and imports, dominates below 1 M; the parse itself is linear).
The tiled command at 0.1 -> 0.3 M: ~ n^0.86 (fixed costs: 24 tiles, imports). The points
crowd around the stations, so the largest tile holds a fixed share of the scan at any density
(of all points: 6 m tiles with a 1 m margin 25.6 %, 1.61x stored; 2 m with 0.5 m 7.0 %, 2.28x
stored; 2 m with 0.25 m 5.4 %, 1.59x): the tile size must shrink as the scan grows, and the
margin with it, or the largest tile outgrows the memory.

Estimate for 100 M points (not run; from the CPU figures above, so rough): the command

    .venv/bin/python -m addon.formats.tiled demo:100000000 /tmp/theatre_100M.ptx
    /usr/bin/time -v .venv/bin/python -m addon.formats.tiled /tmp/theatre_100M.ptx \
        /tmp/theatre_100M.ply --tile-size 2 --margin 0.5 --ratio 0.1

(tested at 0.3 M with the default tile and margin) meshes 2.28x the points in 154 tiles: mesh
21.5 CPU s x 100^0.94 x 2.28, about 3,700 CPU s; simplify 34.1 x 100^1.06, about 4,500 CPU s plus
the final pass; reading and spilling a few hundred; about 2.5 CPU hours, 1.5-2.5 h of wall time on
two quiet cores; the PTX (about 5 GB) takes 10-20 min to simulate and write. Peak memory: the
largest tile, 7 M points, about 6-7 GB in meshing (0.9 KB a point at 1 M); the global final pass
holds 20 % of about 155 M faces, 31 M, at about 330 B a face, 11-14 GB: within 24 GB, with
``--final seam`` about 7 GB. The 0.5 m margin (half the default at 18x the density) is not
validated at that density: the seam test runs at 0.3 M with 1 m.

Notes (2026-12-17, the 100 M run, partial; shared machine, nice 10 beside others' work):
``python -m addon.formats.tiled demo:105000000 /tmp/big100/theatre_100M.ptx`` wrote 100,219,341
points (5.06 GB PTX) in 11 min 17 s wall, 261 CPU s, 354 MB peak. Split into 2 m tiles with a
0.5 m margin: 180 tiles, 235.0 M stored points (2.34x), the largest 7.06 M (7.0 %), 290 s wall,
4.1 GB peak. This run found that every tile denoised both stations' whole ~50 M-pixel range
images (fixed by ``tiles.crop_grid``: a 130 k-point tile 66.7 -> 1.9 CPU s). After the fix, run on
the split store (``... /tmp/big100/theatre_100M.ply.tiles/tiles /tmp/big100/theatre_100M.ply
--work /tmp/big100/work2 --tile-size 2 --margin 0.5 --ratio 0.1``): 113 of 180 tiles (55.5 % of
the stored points, 84.5 M faces meshed -> 28.6 M) in 57.5 CPU min and 75 min wall, peak RSS
5.5 GB including the largest tile (254.9 s wall). The stop ended before the remaining tiles and
the global final pass: the whole run's time and peak are still to be measured on a quiet machine.

Notes (2026-12-17, 17:42-18:10, main at 37371e9; shared 2-core machine, load 6.7-9 the whole
time, others' benchmarks beside: the wall times are 2.4-3x the CPU times, so compare CPU; one
size per call under the lock, ratio 0.1, the demo PTX file read, fused mesh; 4 M as read,mesh
then simplify; ``tests/bench/results/growth.svg``):

    B="tests/bench/bench_growth.py --cache /tmp/clean_growth --append /tmp/clean_growth/growth.json
       --out /tmp/clean_growth/growth.svg --timeout 590"
    .venv/bin/python $B --sizes 1;  .venv/bin/python $B --sizes 2
    .venv/bin/python $B --sizes=4 --stages read,mesh;  .venv/bin/python $B --sizes=4 --stages simplify

=========  =========  ====================  =======================  =======================
points     faces      read: wall/CPU, peak  mesh: wall/CPU s, peak   simplify: wall/CPU, peak
=========  =========  ====================  =======================  =======================
954,650    1,522,621  4.3 / 1.6 s, 237 MiB  55.5 / 20.7 s, 898 MiB   82.4 / 33.7 s, 701 MiB
1,910,099  3,079,033  5.4 / 2.3 s, 302 MiB  110.3 / 40.7 s, 1.6 GiB  126.0 / 48.2 s, 1.2 GiB
3,817,842  6,194,586  10.4 / 3.2 s, 432 MiB 214.2 / 77.4 s, 3.0 GiB  271.6 / 114.2 s, 1.7 GiB
=========  =========  ====================  =======================  =======================

Fitted exponents, 1 -> 4 M (wall / CPU / peak memory): read n^0.63 / n^0.49 / n^0.43 (a fixed
cost of imports and kernel loading, about 1 CPU s and 200 MiB, dominates; the parse is linear),
mesh n^0.97 / n^0.95 / n^0.88 (linear: 20 CPU s and about 0.8 KB a point per million points),
simplify n^0.86 / n^0.88 / n^0.67 (the 1 M simplify carries a fixed few seconds; its peak is the
mesh it is given plus its own buffers, 290-470 B a face). Nothing grows faster than linearly
from 1 to 4 M. Linear extrapolation of the CPU (rough): 12 M mesh about 245 CPU s and 9 GB,
simplify about 360 CPU s; the 12 M point and the tiled 4 M point did not get a turn of the
heavy lock before the stop.

Notes (2026-12-17, 20:38-20:54, branch scale at f013b96 + the tiles package; shared 2-core
machine, load 4.3-5.5 at the ends of the runs, others' benchmarks and a film render beside; 12 M
as read,mesh then simplify, one hold of the lock each; the PTX file generated earlier, niced):

    B="tests/bench/bench_growth.py --cache /tmp/scale_growth --append /tmp/scale_growth/growth.json
       --out /tmp/scale_growth/growth.svg --tiled-from file"
    .venv/bin/python $B --sizes=12 --stages read,mesh --timeout 900    # 6 min 39 s, 8.7 GB peak
    .venv/bin/python $B --sizes=12 --stages simplify --timeout 900     # 9 min 44 s

==========  ==========  ====================  =======================  ========================
points      faces       read: wall/CPU, peak  mesh: wall/CPU s, peak   simplify: wall/CPU, peak
==========  ==========  ====================  =======================  ========================
11,455,883  18,540,030  18.1 / 8.9 s, 944 MiB 365.1 / 241.5 s, 8.5 GiB 391.6 / 320.3 s, 4.2 GiB
==========  ==========  ====================  =======================  ========================

(simplify to 1,854,892 faces). With the 1-4 M rows above, fitted 1 -> 11.5 M (wall / CPU / peak
memory): read n^0.60 / n^0.68 / n^0.56 (the fixed second and 200 MiB of imports and kernel
loading still weigh at 1 M), mesh n^0.76 / n^0.99 / n^0.92, simplify n^0.65 / n^0.94 / n^0.72.
The wall exponents are below the CPU ones because the 1-4 M runs had load 6.7-9 and the 12 M run
4-5.5: CPU is what compares, and it is linear for meshing and slightly below linear for
simplification. Memory: meshing 0.76 KB a point at 11.5 M (8.5 GiB), so an in-memory 100 M-point
mesh would need about 65 GB (n^0.92): it cannot fit 24 GB, which is what the tiles are for.

The 100 M-point tiled run (issue 18 item 2, 2 m tiles, 0.5 m margin, 10 %) is drawn hollow with
``--add-point "100219341,9000,23366610944,tiled,5863,NOTE"``: its 9,000 s wall and 5,863 CPU s
are the resumed part only (tiles 115-180 of 180 and the global final pass); the split (290 s
wall) and tiles 1-114 (57.5 CPU min) ran before it, so the whole job took about 9,300 CPU s plus
the split, with a 21.8 GiB peak (the global pass). It is not fitted. For scale: the in-memory CPU
exponents extrapolated to 100 M give about 2,100 CPU s to mesh and 2,500 to simplify, about
4,600 with the read, so the tiles cost about twice the CPU of a run that could not fit: they
store 2.34x the points (the margins) and mesh and simplify each twice (the tile, then the
global pass over 47.7 M kept faces).

Seam check of that output (:mod:`addon.core.tiles.seams`; ``python -m addon.formats.tiled
/tmp/big100/theatre_100M.ply.tiles/tiles /tmp/big100/theatre_100M.ply --only-check``, 9.6 M
vertices, 15.9 M faces, under the lock: 102 CPU s for the borders and the control, 3.7 GB peak
with the mesh). Default band: 3 median edges, 49 mm either side of 568.5 m of inner border;
"across": surfaces the border lines cross (the walls that stand in border planes, 434 m², are
counted apart); control: the same band along the lines midway between the borders:

===================  ==============  ==============  ==============
per m² of surface    border band     control band    away
===================  ==============  ==============  ==============
faces                9,282           9,377           9,496
open edges           1,172           1,523           1,807
non-manifold edges   0.17 (32)       0.043 (6)       0.041 (53)
doubled faces        0.037 (7)       0.0072 (1)      0.0008 (1)
===================  ==============  ==============  ==============

No dense strip (the face density of the band is the rest's), no cracks (fewer open edges at the
borders than elsewhere). What is left at the borders is small but real: 12 doubled faces (7 across,
5 in border planes) and 55 non-manifold edges (32 + 23), of 108 in the whole mesh, 40 of them
within 3 mm of a line: one per 10-15 m of border. Every doubled face repeats its twin's three
vertices wound the other way, all but one within 5 mm of a line: two tiles made the same border
triangle with opposite windings, and stitch() took a face and its reverse for two faces (fixed
after this run: the key is the sorted corners; the 300 k seam test had 4 such pairs with the
global final pass and 5 with the seam pass, unseen until then). The non-manifold edges at the lines are not
explained: the stitch's conflict pass keeps one tile's faces at every edge with more than two,
so they come out of the global simplification, perhaps around those double layers; a rerun of
the global pass (45 min, 21.8 GiB) would tell, and did not fit this session.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

LOCK = "/tmp/heavy.lock"
LOCKED = ["flock", LOCK]        # [] with --no-lock: the caller holds the lock for the whole run


def _peak_reset():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


#: ``--stages``: the in-memory stages one child runs. ``read,mesh`` keeps the mesh (positions,
#: triangles, colours: what simplify takes) in ``--cache`` for a later ``simplify`` child, so a
#: large size can be measured in two shorter holds of the lock; that child's peak counts the
#: same arrays the one-process run holds when it simplifies (the scan set is freed before).
STAGES = ("read,mesh,simplify", "read,mesh", "simplify")


def _mesh_file(cache, n_points):
    return Path(cache) / f"growth_mesh_{n_points}.npz"


def child(n_points: int, cache: str, ratio: float, stages="read,mesh,simplify") -> None:
    """One in-memory run of ``stages`` (see :data:`STAGES`); prints one JSON line of
    stage -> (wall seconds, peak MiB, CPU seconds of the process, all threads)."""
    import numpy as np

    from addon.core.scanmesh import mesh_scan_set
    from addon.core.simplify import simplify
    from addon.formats import read
    from addon.formats.demo_scan import default_scan_path

    out = {"points": n_points, "stages": stages}
    if stages.startswith("read"):
        path = default_scan_path(cache, n_points)
        _peak_reset()
        t, c = time.perf_counter(), time.process_time()
        scan_set = read(path)
        out["read"] = (time.perf_counter() - t, _peak_mib(), time.process_time() - c)
        out["points"] = scan_set.n_points
        _peak_reset()
        t, c = time.perf_counter(), time.process_time()
        positions, triangles, birth = mesh_scan_set(scan_set)[:3]
        out["mesh"] = (time.perf_counter() - t, _peak_mib(), time.process_time() - c)
        out["faces"] = len(triangles)
        colors = scan_set.colors[birth]
        del scan_set
        if stages == "read,mesh":
            np.savez(_mesh_file(cache, n_points), positions=positions, triangles=triangles,
                     colors=colors, points=out["points"])
    else:
        with np.load(_mesh_file(cache, n_points)) as kept:
            positions, triangles, colors = kept["positions"], kept["triangles"], kept["colors"]
            out["points"] = int(kept["points"])
        out["faces"] = len(triangles)
    if stages.endswith("simplify"):
        _peak_reset()
        t, c = time.perf_counter(), time.process_time()
        result = simplify(positions, triangles, target_ratio=ratio, attributes={"colors": colors})
        out["simplify"] = (time.perf_counter() - t, _peak_mib(), time.process_time() - c)
        out["faces_out"] = len(result[1])
        if stages == "simplify":
            _mesh_file(cache, n_points).unlink()
    print("RESULT " + json.dumps(out), flush=True)


def run_in_memory(n_points, cache, ratio, timeout, stages="read,mesh,simplify"):
    if stages.startswith("read"):
        _scan_file(n_points, cache, timeout)
    elif not _mesh_file(cache, n_points).is_file():
        raise SystemExit(f"bench_growth: --stages simplify needs the mesh a --stages read,mesh "
                         f"run keeps ({_mesh_file(cache, n_points)})")
    proc = subprocess.run(LOCKED + ["timeout", str(timeout), sys.executable, __file__, "--child",
                           str(n_points), "--cache", cache, "--ratio", str(ratio),
                           "--stages", stages], capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            # the machine's 1-minute load at the end: the runs' wall times are only comparable
            # at a similar load (their CPU times more so)
            return dict(json.loads(line[7:]), load=round(os.getloadavg()[0], 1))
    raise RuntimeError(f"in-memory run at {n_points} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")


def _scan_file(n_points, cache, timeout):
    """The demo PTX file of ``n_points`` in ``cache``, generated first (niced, not timed)."""
    from addon.formats.demo_scan import default_scan_path

    subprocess.run(["nice", "-n", "10", sys.executable, "-c",
                    f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
                    f"from addon.formats.demo_scan import default_scan_path; "
                    f"print(default_scan_path({cache!r}, {n_points}))"], check=True, timeout=timeout)
    path = Path(default_scan_path(cache, n_points))
    assert path.is_file()
    return path


def run_tiled(n_points, ratio, tile_size, timeout, work, margin=None, source=None):
    """The tiled command on ``source`` (a scan file, streamed into the tiles) or ``demo:N``."""
    out = Path(work) / f"tiled_{n_points}.ply"
    cmd = LOCKED + ["/usr/bin/time", "-v", "timeout", str(timeout), sys.executable, "-m",
           "addon.formats.tiled", str(source or f"demo:{n_points}"), str(out), "--tile-size", str(tile_size),
           "--ratio", str(ratio)]
    if margin is not None:
        cmd += ["--margin", str(margin)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"tiled run at {n_points} failed ({proc.returncode}):\n{proc.stdout[-1500:]}"
                           f"\n{proc.stderr[-1500:]}")
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr).group(1)) / 1024.0
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", proc.stderr).group(1)
    seconds = sum(float(x) * 60 ** i for i, x in enumerate(reversed(wall.split(":"))))
    cpu = sum(float(re.search(rf"{kind} time \(seconds\): ([\d.]+)", proc.stderr).group(1))
              for kind in ("User", "System"))
    split = re.search(r"split ([\d,]+) points into (\d+) tiles \(([\d.]+) s\)", proc.stdout)
    last = proc.stdout.strip().splitlines()[-1]
    faces = re.search(r"([\d,]+) meshed -> ([\d,]+) faces", last)
    out.unlink(missing_ok=True)
    return {"points": int(split.group(1).replace(",", "")), "tiles": int(split.group(2)),
            "split_seconds": float(split.group(3)), "tiled": (seconds, rss, cpu),
            "faces": int(faces.group(1).replace(",", "")), "faces_out": int(faces.group(2).replace(",", "")),
            "command": " ".join(cmd[len(LOCKED):]), "load": round(os.getloadavg()[0], 1)}


def fit_exponent(xs, ys):
    """Least-squares slope of log y against log x (nan with fewer than two points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y > 0]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx > 0 else float("nan")


COLORS = {"read": "#1f77b4", "mesh": "#2ca02c", "simplify": "#d62728", "tiled": "#9467bd"}
#: the plot's panels: (index into a series point (points, wall s, peak MiB, CPU s), title)
PANELS = ((1, "wall seconds"), (3, "CPU seconds (all threads)"), (2, "peak memory (MiB)"))


def write_svg(path, series, exponents, title=""):
    """Three log-log panels (wall seconds, CPU seconds, peak MiB against points), one line per
    stage with its fitted exponent in the legend; ``series[stage] = [(points, wall s, peak MiB,
    CPU s or nan)]``, ``exponents[stage] = (wall, CPU, memory)``. Points measured outside this
    benchmark (``--add-point``) are drawn hollow."""
    W, H, pad = 420, 360, 60
    # what each partial point (one with a note) covers, printed under the panels
    notes = sorted({(stage, p[0], p[5]) for stage, pts in series.items() for p in pts if len(p) > 5 and p[5]})
    # wrapped to the figure's width (about 6 px a character at 11 px)
    foot_lines = [(stage, line) for stage, points, note in notes
                  for line in textwrap.wrap(f"* {stage}, {points:,} points (hollow, not in the fit): {note}",
                                            (len(PANELS) * W - 2 * pad) // 6)]
    foot = 15 * len(foot_lines) + (8 if foot_lines else 0)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{len(PANELS) * W}" height="{H + foot}" '
             f'font-family="sans-serif" font-size="11">',
             f'<rect width="{len(PANELS) * W}" height="{H + foot}" fill="white"/>']
    for k, (stage, line) in enumerate(foot_lines):
        parts.append(f'<text x="{pad}" y="{H + 4 + 15 * k}" fill="{COLORS.get(stage, "black")}">'
                     f'{_xml(line)}</text>')
    if title:
        parts.append(f'<text x="{len(PANELS) * W / 2}" y="16" text-anchor="middle" '
                     f'font-size="12">{_xml(title)}</text>')
    all_x = [p[0] for s in series.values() for p in s]
    for panel, (col, label) in enumerate(PANELS):
        ox = panel * W
        all_y = [p[col] for s in series.values() for p in s if p[col] > 0]
        if not all_x or not all_y:
            continue
        x0, x1 = math.floor(math.log10(min(all_x))), math.ceil(math.log10(max(all_x)))
        y0, y1 = math.floor(math.log10(min(all_y))), math.ceil(math.log10(max(all_y)))
        x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)

        def X(v):
            return ox + pad + (math.log10(v) - x0) / (x1 - x0) * (W - 2 * pad)

        def Y(v):
            return H - pad - (math.log10(v) - y0) / (y1 - y0) * (H - 2 * pad)

        parts.append(f'<rect x="{ox + pad}" y="{pad}" width="{W - 2 * pad}" height="{H - 2 * pad}" '
                     f'fill="none" stroke="black"/>')
        for e in range(x0, x1 + 1):
            parts.append(f'<line x1="{X(10 ** e):.1f}" y1="{pad}" x2="{X(10 ** e):.1f}" '
                         f'y2="{H - pad}" stroke="#ddd"/>')
            parts.append(f'<text x="{X(10 ** e):.1f}" y="{H - pad + 14}" '
                         f'text-anchor="middle">1e{e}</text>')
        for e in range(y0, y1 + 1):
            parts.append(f'<line x1="{ox + pad}" y1="{Y(10 ** e):.1f}" x2="{ox + W - pad}" '
                         f'y2="{Y(10 ** e):.1f}" stroke="#ddd"/>')
            parts.append(f'<text x="{ox + pad - 4}" y="{Y(10 ** e) + 4:.1f}" '
                         f'text-anchor="end">1e{e}</text>')
        parts.append(f'<text x="{ox + W / 2}" y="{H - 15}" text-anchor="middle">points</text>')
        parts.append(f'<text x="{ox + W / 2}" y="{pad - 22}" text-anchor="middle" '
                     f'font-size="13">{label}</text>')
        for k, (stage, pts) in enumerate(series.items()):
            pts = sorted(p for p in pts if p[col] > 0)
            color = COLORS.get(stage, "black")
            if len(pts) > 1:
                d = " ".join(f"{X(p[0]):.1f},{Y(p[col]):.1f}" for p in pts)
                parts.append(f'<polyline points="{d}" fill="none" stroke="{color}" stroke-width="2"/>')
            for p in pts:
                fill = "white" if len(p) > 4 and p[4] else color
                parts.append(f'<circle cx="{X(p[0]):.1f}" cy="{Y(p[col]):.1f}" r="3.5" '
                             f'fill="{fill}" stroke="{color}" stroke-width="1.5"/>')
            exp = exponents[stage][panel]
            text = f"n^{exp:.2f}" if exp == exp else "no fit"
            fitted = sum(_fitted(p, col) for p in pts)
            partial = len(pts) - fitted
            parts.append(f'<text x="{ox + pad + 8}" y="{pad + 16 + 14 * k}" fill="{color}">'
                         f'{stage}: {text} ({fitted} sizes' + (f"; +{partial} partial*, not fitted" if partial else "")
                         + ')</text>')
    parts.append("</svg>")
    Path(path).write_text("\n".join(parts) + "\n")


def _xml(text):
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def parse_point(text):
    """A point measured outside this benchmark, ``POINTS,SECONDS,PEAK_BYTES,STAGE[,CPU_SECONDS[,NOTE]]``
    (for example the 100 M-point tiled command under ``/usr/bin/time -v``), as a run row.

    A NOTE (the rest of the text, commas and all) says what the figures cover when it is not the
    whole run, for example only the part of a resumed job that ran this time: the plot prints it
    under the panels and leaves the point out of the fitted exponents (it is not the same measure
    as the others)."""
    fields = [f.strip() for f in text.split(",", 5)]
    if len(fields) < 4:
        raise argparse.ArgumentTypeError(
            f"--add-point {text!r}: expected POINTS,SECONDS,PEAK_BYTES,STAGE[,CPU_SECONDS[,NOTE]]")
    stage = fields[3]
    if stage not in COLORS:
        raise argparse.ArgumentTypeError(f"--add-point {text!r}: stage {stage!r} is not one of "
                                         f"{', '.join(COLORS)}")
    try:
        points, seconds, peak = int(fields[0]), float(fields[1]), float(fields[2])
        cpu = float(fields[4]) if len(fields) >= 5 and fields[4] else float("nan")
    except ValueError:
        raise argparse.ArgumentTypeError(f"--add-point {text!r}: POINTS must be a whole number, "
                                         "SECONDS, PEAK_BYTES and CPU_SECONDS numbers") from None
    if points <= 0 or seconds <= 0 or peak <= 0:
        raise argparse.ArgumentTypeError(f"--add-point {text!r}: POINTS, SECONDS and PEAK_BYTES "
                                         "must be positive")
    row = {"points": points, stage: (seconds, peak / 2 ** 20, cpu), "external": True}
    if len(fields) == 6 and fields[5]:
        row["note"] = fields[5]
    return row


def series_of(rows):
    """``{stage: [(points, wall s, peak MiB, CPU s or nan, external, note)]}`` of the run rows
    (note: "" for a whole run, else what a point measured elsewhere covers)."""
    series = {stage: [] for stage in COLORS}
    for r in rows:
        for stage in series:
            if stage in r:
                v = r[stage]
                series[stage].append((r["points"], v[0], v[1], v[2] if len(v) > 2 else float("nan"),
                                      bool(r.get("external")), str(r.get("note", ""))))
    return {k: v for k, v in series.items() if v}


def _fitted(p, col):
    """Whether point ``p`` of a series counts in the fit of column ``col``: measured there, and a
    whole run (a point with a note covers only part of one)."""
    return p[col] == p[col] and not (len(p) > 5 and p[5])


def fit_series(series):
    """``{stage: (wall, CPU, memory exponent)}``, in the order of :data:`PANELS`; points with a
    note (part of a run) are left out."""
    return {k: tuple(fit_exponent([p[0] for p in v if _fitted(p, col)],
                                  [p[col] for p in v if _fitted(p, col)]) for col, _ in PANELS)
            for k, v in series.items()}


def _write_json(path, rows, exponents):
    tmp = Path(f"{path}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps({"runs": rows, "exponents": exponents}, indent=1))
    os.replace(tmp, path)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="1,4,12", help="in-memory sizes, millions of points")
    parser.add_argument("--tiled", default="", help="tiled sizes, millions of points")
    parser.add_argument("--tile-size", type=float, default=6.0)
    parser.add_argument("--margin", type=float, default=None, help="tile margin (m); default the command's")
    parser.add_argument("--tiled-from", choices=("file", "demo"), default="file",
                        help="tiled input: the same demo PTX file the in-memory run reads, streamed "
                        "into the tiles (default), or demo:N streamed from the simulator")
    parser.add_argument("--ratio", type=float, default=0.1)
    parser.add_argument("--cache", default=None, help="folder of the demo PTX files (kept)")
    parser.add_argument("--timeout", type=int, default=600, help="seconds per run")
    parser.add_argument("--out", default="growth.svg")
    parser.add_argument("--json", default=None, help="also write the figures as JSON")
    parser.add_argument("--merge", nargs="*", default=[],
                        help="JSON files of earlier runs (--json) to plot and fit together with this one")
    parser.add_argument("--append", default=None, metavar="JSON",
                        help="read the runs in this JSON file (when it exists), add this call's and "
                        "write them all back after every run: one size per call, each call a short "
                        "hold of the lock, one plot of them all")
    parser.add_argument("--add-point", type=parse_point, action="append", default=[],
                        metavar="POINTS,SECONDS,PEAK_BYTES,STAGE[,CPU_SECONDS[,NOTE]]",
                        help="a point measured elsewhere (stage read, mesh, simplify or tiled), for "
                        "example the 100 M-point tiled command; repeatable; drawn hollow; a NOTE says "
                        "what part of a run it covers (printed under the plot, not fitted)")
    parser.add_argument("--title", default="", help="a line above the plot (machine, load, date)")
    parser.add_argument("--no-lock", action="store_true",
                        help=f"do not take {LOCK} per run (run the whole benchmark under flock instead)")
    parser.add_argument("--stages", choices=STAGES, default=STAGES[0],
                        help="in-memory stages per process: all three (default), or read,mesh "
                        "then (another call) simplify, for a size too long for one hold of the lock")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.no_lock:
        LOCKED.clear()
    cache = args.cache or str(Path(tempfile.gettempdir()) / "scanreel_growth_cache")
    if args.child is not None:
        child(args.child, cache, args.ratio, args.stages)
        return 0
    rows = []
    for earlier in args.merge + ([args.append] if args.append and Path(args.append).is_file() else []):
        rows += json.loads(Path(earlier).read_text())["runs"]
    # a point given again (the same size, stage and source) replaces the earlier one
    for point in args.add_point:
        stage = next(k for k in point if k in COLORS)
        rows = [r for r in rows if not (r.get("external") and r["points"] == point["points"]
                                        and stage in r)]
        rows.append(point)

    def report(final=False):
        """Fit, plot and save after every run, so a run cut short by its time limit keeps the others."""
        series = series_of(rows)
        exponents = fit_series(series)
        write_svg(args.out, series, exponents, args.title)
        for path in {args.json, args.append} - {None}:
            _write_json(path, rows, exponents)
        if final:
            # CPU seconds (all threads) where the runs recorded them: on a shared machine the
            # wall time follows the load, the CPU time much less
            for stage, (et, ec, em) in exponents.items():
                sizes = sorted({p[0] for p in series[stage] if not (len(p) > 5 and p[5])})
                if not sizes:
                    print(f"fitted exponent {stage:>8}: none (only partial points)")
                    continue
                print(f"fitted exponent {stage:>8}: wall time ~ points^{et:.2f}, CPU time ~ "
                      f"points^{ec:.2f}, peak memory ~ points^{em:.2f} ({len(sizes)} sizes, "
                      f"{sizes[0]:,}-{sizes[-1]:,} points)")
            print(f"plot: {args.out}")

    for m in [float(s) for s in args.sizes.split(",") if s]:
        r = run_in_memory(int(m * 1e6), cache, args.ratio, args.timeout, args.stages)
        rows.append(r)
        print(f"in memory {r['points']:>11,} points, {r['faces']:,} faces"
              + (f" -> {r['faces_out']:,}" if "faces_out" in r else "") + ": " +
              ", ".join(f"{s} {r[s][0]:.1f} s ({r[s][2]:.1f} CPU s) / {r[s][1]:,.0f} MiB"
                        for s in ("read", "mesh", "simplify") if s in r),
              flush=True)
        report()
    with tempfile.TemporaryDirectory() as work:
        for m in [float(s) for s in args.tiled.split(",") if s]:
            source = _scan_file(int(m * 1e6), cache, args.timeout) if args.tiled_from == "file" else None
            r = run_tiled(int(m * 1e6), args.ratio, args.tile_size, args.timeout, work, args.margin, source)
            rows.append(r)
            print(f"tiled     {r['points']:>11,} points, {r['tiles']} tiles, {r['faces']:,} faces -> "
                  f"{r['faces_out']:,}: {r['tiled'][0]:.1f} s ({r['tiled'][2]:.1f} CPU s) / "
                  f"{r['tiled'][1]:,.0f} MiB peak "
                  f"(split incl. simulation {r['split_seconds']:.1f} s)  [{r['command']}]", flush=True)
            report()
    report(final=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
