"""Cluster film benchmark: frames per minute with 1 and 2 local Dask workers against one
``render/movie.py`` process rendering the same frames.

Goal (issue 19): the cluster path costs at most 10 % on one worker (its Blender starts, the
saved scene each task loads, the scheduler). All three runs render the same scene, camera
path, settings and frames from scratch into fresh folders, one after the other; each time is
the whole command (loading the input included), best of ``--repeat``.

Run as a plain script (not collected by pytest; needs dask and distributed)::

    .venv/bin/python tests/bench/bench_cluster.py [--frames 24] [--resolution 320x180]
                                                  [--samples 16] [--input scan-or-mesh]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "render"))

from conftest import room_geometry, write_path, write_ply  # noqa: E402


def timed(cmd) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--input", type=Path, help="a scan or mesh (default: a generated 6 x 4 x 3 m room)")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scan = args.input
        if scan is None:
            scan = tmp / "room.ply"
            write_ply(scan, *room_geometry(n=60))
        path = write_path(tmp / "shot.json", n_frames=args.frames)
        common = [sys.executable, str(ROOT / "render" / "movie.py"), "--input", str(scan), "--path",
                  str(path), "--resolution", args.resolution, "--samples", str(args.samples),
                  "--no-denoise", "--no-contact-sheet"]
        rows = []
        for label, extra in (("one movie.py process", []),
                             ("cluster, 1 local worker", ["--scheduler", "local:1"]),
                             ("cluster, 2 local workers", ["--scheduler", "local:2"])):
            best = min(timed(common + ["--output", str(tmp / f"out-{len(rows)}-{i}")] + extra)
                       for i in range(args.repeat))
            rows.append((label, best))
        base = rows[0][1]
        print(f"{args.frames} frames at {args.resolution}, {args.samples} spp, Cycles CPU, input {scan.name}")
        print(f"{'run':28s} {'seconds':>8s} {'frames/min':>11s} {'time / one process':>19s}")
        for label, seconds in rows:
            print(f"{label:28s} {seconds:8.1f} {args.frames / seconds * 60:11.1f} {seconds / base:19.3f}")
        print(f"cluster overhead on 1 worker: {(rows[1][1] / base - 1) * 100:+.1f} % (goal: at most +10 %)")


if __name__ == "__main__":
    main()
