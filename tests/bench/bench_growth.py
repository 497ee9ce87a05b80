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
plot is written as SVG (no matplotlib here) with the fitted exponents (slope of log time or log
memory against log points, least squares) in its legend and printed.

    .venv/bin/python tests/bench/bench_growth.py --sizes 1,4,12 --tiled 4,12 --out growth.svg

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


def child(n_points: int, cache: str, ratio: float) -> None:
    """One in-memory run; prints one JSON line of stage -> (seconds, peak MiB)."""
    from addon.core.scanmesh import mesh_scan_set
    from addon.core.simplify import simplify
    from addon.formats import read
    from addon.formats.demo_scan import default_scan_path

    path = default_scan_path(cache, n_points)
    out = {"points": n_points}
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
    _peak_reset()
    t, c = time.perf_counter(), time.process_time()
    result = simplify(positions, triangles, target_ratio=ratio, attributes={"colors": colors})
    out["simplify"] = (time.perf_counter() - t, _peak_mib(), time.process_time() - c)
    out["faces_out"] = len(result[1])
    print("RESULT " + json.dumps(out), flush=True)


def run_in_memory(n_points, cache, ratio, timeout):
    _scan_file(n_points, cache, timeout)
    proc = subprocess.run(LOCKED + ["timeout", str(timeout), sys.executable, __file__, "--child",
                           str(n_points), "--cache", cache, "--ratio", str(ratio)],
                          capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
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
            "command": " ".join(cmd[len(LOCKED):])}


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


def write_svg(path, series, exponents):
    """Two log-log panels (seconds, peak MiB against points); ``series[stage] = [(points, s, MiB)]``."""
    W, H, pad = 460, 340, 60
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{2 * W}" height="{H}" '
             f'font-family="sans-serif" font-size="11">', f'<rect width="{2 * W}" height="{H}" fill="white"/>']
    all_x = [p[0] for s in series.values() for p in s]
    for panel, (col, label) in enumerate(((1, "seconds"), (2, "peak memory (MiB)"))):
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
            parts.append(f'<line x1="{X(10 ** e):.1f}" y1="{pad}" x2="{X(10 ** e):.1f}" y2="{H - pad}" stroke="#ddd"/>')
            parts.append(f'<text x="{X(10 ** e):.1f}" y="{H - pad + 14}" text-anchor="middle">1e{e}</text>')
        for e in range(y0, y1 + 1):
            parts.append(f'<line x1="{ox + pad}" y1="{Y(10 ** e):.1f}" x2="{ox + W - pad}" y2="{Y(10 ** e):.1f}" stroke="#ddd"/>')
            parts.append(f'<text x="{ox + pad - 4}" y="{Y(10 ** e) + 4:.1f}" text-anchor="end">1e{e}</text>')
        parts.append(f'<text x="{ox + W / 2}" y="{H - 15}" text-anchor="middle">points</text>')
        parts.append(f'<text x="{ox + W / 2}" y="{pad - 25}" text-anchor="middle" font-size="13">{label}</text>')
        for k, (stage, pts) in enumerate(series.items()):
            pts = sorted(p for p in pts if p[col] > 0)
            color = COLORS.get(stage, "black")
            if len(pts) > 1:
                d = " ".join(f"{X(p[0]):.1f},{Y(p[col]):.1f}" for p in pts)
                parts.append(f'<polyline points="{d}" fill="none" stroke="{color}" stroke-width="2"/>')
            for p in pts:
                parts.append(f'<circle cx="{X(p[0]):.1f}" cy="{Y(p[col]):.1f}" r="3" fill="{color}"/>')
            exp = exponents[stage][panel]
            parts.append(f'<text x="{ox + pad + 8}" y="{pad + 16 + 14 * k}" fill="{color}">{stage}: '
                         f'exponent {exp:.2f}</text>')
    parts.append("</svg>")
    Path(path).write_text("\n".join(parts))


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
    parser.add_argument("--no-lock", action="store_true",
                        help=f"do not take {LOCK} per run (run the whole benchmark under flock instead)")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.no_lock:
        LOCKED.clear()
    cache = args.cache or str(Path(tempfile.gettempdir()) / "scanreel_growth_cache")
    if args.child is not None:
        child(args.child, cache, args.ratio)
        return 0
    rows = []
    for earlier in args.merge:
        rows += json.loads(Path(earlier).read_text())["runs"]

    def report(final=False):
        """Fit, plot and save after every run, so a run cut short by its time limit keeps the others."""
        series = {"read": [], "mesh": [], "simplify": [], "tiled": []}
        for r in rows:
            for stage in series:
                if stage in r:
                    series[stage].append((r["points"], r[stage][0], r[stage][1]))
        series = {k: v for k, v in series.items() if v}
        exponents = {k: (fit_exponent([p[0] for p in v], [p[1] for p in v]),
                         fit_exponent([p[0] for p in v], [p[2] for p in v])) for k, v in series.items()}
        write_svg(args.out, series, exponents)
        if args.json:
            Path(args.json).write_text(json.dumps({"runs": rows, "exponents": exponents}, indent=1))
        if final:
            for stage, (et, em) in exponents.items():
                # CPU seconds (all threads) where the runs recorded them: on a shared machine the
                # wall time follows the load, the CPU time much less
                cpu = [(r["points"], r[stage][2]) for r in rows if stage in r and len(r[stage]) > 2]
                ec = fit_exponent([p[0] for p in cpu], [p[1] for p in cpu])
                print(f"fitted exponent {stage:>8}: time ~ points^{et:.2f}, CPU time ~ points^{ec:.2f} "
                      f"({len(cpu)} sizes), peak memory ~ points^{em:.2f}")
            print(f"plot: {args.out}")

    for m in [float(s) for s in args.sizes.split(",") if s]:
        r = run_in_memory(int(m * 1e6), cache, args.ratio, args.timeout)
        rows.append(r)
        print(f"in memory {r['points']:>11,} points, {r['faces']:,} faces -> {r['faces_out']:,}: " +
              ", ".join(f"{s} {r[s][0]:.1f} s ({r[s][2]:.1f} CPU s) / {r[s][1]:,.0f} MiB"
                        for s in ("read", "mesh", "simplify")),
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
