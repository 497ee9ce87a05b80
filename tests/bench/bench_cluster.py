"""Cluster film benchmark: frames per minute with 1 and 2 local Dask workers against one
``render/movie.py`` process rendering the same frames.

Goal (issue 19): the cluster path costs at most 10 % on one worker (its Blender starts, the
saved scene each task loads, the scheduler). All three runs render the same scene, camera
path, settings and frames from scratch into fresh folders, one after the other; each time is
the whole command (loading the input included), best of ``--repeat``.

Run as a plain script (not collected by pytest; needs dask and distributed)::

    .venv/bin/python tests/bench/bench_cluster.py [--frames 24] [--resolution 320x180]
                                                  [--samples 16] [--input scan-or-mesh]
                                                  [--baseline-root OTHER_CHECKOUT]

``--baseline-root`` adds a 1-worker cluster run of another checkout's ``render/movie.py`` (an
older commit, e.g. ``git archive COMMIT | tar -x -C /tmp/base``) to the same run, right after
the one-process run, for a before/after on one machine state.

Before the long-lived worker Blenders (one fresh Blender and scene load per task), 12 frames
320x180 16 spp on the 2-core machine at load about 1: one process 59.8 s, 1 worker 89.4 s
(+49.5 %), 2 workers 94.6 s.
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
    ap.add_argument("--baseline-root", type=Path, help="another checkout whose cluster path is timed too")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scan = args.input
        if scan is None:
            scan = tmp / "room.ply"
            write_ply(scan, *room_geometry(n=60))
        path = write_path(tmp / "shot.json", n_frames=args.frames)
        def movie(root):
            return [sys.executable, str(root / "render" / "movie.py"), "--input", str(scan), "--path",
                    str(path), "--resolution", args.resolution, "--samples", str(args.samples),
                    "--no-denoise", "--no-contact-sheet"]

        runs = [("one movie.py process", movie(ROOT), []),
                ("cluster, 1 local worker", movie(ROOT), ["--scheduler", "local:1"]),
                ("cluster, 2 local workers", movie(ROOT), ["--scheduler", "local:2"])]
        if args.baseline_root:
            runs.insert(1, ("baseline: 1 local worker", movie(args.baseline_root.resolve()),
                            ["--scheduler", "local:1"]))
        rows = []
        for label, common, extra in runs:
            best = min(timed(common + ["--output", str(tmp / f"out-{len(rows)}-{i}")] + extra)
                       for i in range(args.repeat))
            rows.append((label, best))
        base = rows[0][1]
        print(f"{args.frames} frames at {args.resolution}, {args.samples} spp, Cycles CPU, input {scan.name}")
        print(f"{'run':28s} {'seconds':>8s} {'frames/min':>11s} {'time / one process':>19s}")
        for label, seconds in rows:
            print(f"{label:28s} {seconds:8.1f} {args.frames / seconds * 60:11.1f} {seconds / base:19.3f}")
        one = dict(rows)["cluster, 1 local worker"]
        print(f"cluster overhead on 1 worker: {(one / base - 1) * 100:+.1f} % (goal: at most +10 %)")
        if args.baseline_root:
            print(f"baseline ({args.baseline_root}) overhead on 1 worker: "
                  f"{(dict(rows)['baseline: 1 local worker'] / base - 1) * 100:+.1f} %")


if __name__ == "__main__":
    main()
