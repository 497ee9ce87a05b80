"""Cluster film benchmark: frames per minute with 1 and 2 local Dask workers against one
``render/movie.py`` process rendering the same frames.

Goal (issue 19): the cluster path costs at most 10 % on one worker (its Blender starts, the
saved scene each worker loads, the scheduler). Every run is the same command line (same input,
camera path, frames and settings) but for ``--scheduler``, rendering from scratch into a fresh
folder. Each run is timed end to end, from the command's start to its last frame on disk (a
frame is on disk when it is renamed into place, after its sidecar: the file's change time), and
to the command's exit; separately, the steady-state seconds per frame (the time between the
moment every worker has finished its first frame and the last frame, per frame after that),
and the CPU seconds of the command and every process it waited for (its Blender servers
included). Every run must exit 0 with exactly the film's frames and no partial file, and
every frame must have the same pixels as the one-process run's. With ``--repeat R`` the three
commands run R times, interleaved (in a rotated order each round, so a load change on the
shared machine does not fall on one of them only); the best of each is compared.

Run as a plain script (not collected by pytest; needs dask and distributed)::

    .venv/bin/python tests/bench/bench_cluster.py [--frames 24] [--resolution 320x180]
                                                  [--samples 16] [--input scan-or-mesh]
                                                  [--repeat R] [--baseline-root OTHER_CHECKOUT]

``--baseline-root`` adds a 1-worker cluster run of another checkout's ``render/movie.py`` (an
older commit, e.g. ``git archive COMMIT | tar -x -C /tmp/base``) to every round, for a
before/after on one machine state.

Before the long-lived worker Blenders (one fresh Blender and scene load per task), 12 frames
320x180 16 spp on the 2-core machine at load about 1: one process 59.8 s, 1 worker 89.4 s
(+49.5 %), 2 workers 94.6 s.

With the servers started before the client imports bpy and preloaded with the scene (d51fc7d),
``--frames 12 --resolution 320x180 --samples 16`` under the heavy lock, load 1.3-3.5 (rising
during the run, neighbours' unlocked tests): to the last frame one process 59.5 s, 1 worker
78.2 s (+31 %), 2 workers 70.6 s. The start is hidden (first frame on disk 7.4 s vs 7.9 s); the
gap is in the steady state (4.74 vs 6.40 s per frame), which alone, server against one
process rendering the same 4 frames back to back, was equal within the noise (13.3-15.4 s vs
13.0-14.6 s per frame at load 4): read it as the load rising, not as a measured cost.
Two unlocked back-to-back pairs (6 frames 160x90 16 spp, nice 5, load about 4), last frame
on disk, 1 worker against one process: 23.4 s vs 27.7 s (one process first), 29.9 s vs
30.5 s (the cluster first); first frame 11.0 vs 9.0 s and 8.3 vs 9.8 s.

The lead's quiet run at e2d0a92 (``--frames 12 --resolution 320x180 --samples 16 --repeat
2``, nothing else running): one process 92.2 s to the last frame (7.36 s a frame, 174.7 CPU
s), 1 worker 115.3 s (+25 %; 9.24 s a frame, 220.1 CPU s), 2 workers 110.8 s. Per process
(/proc utime + stime between the first and the last frame, load about 4): the client took
0.08 of a core while its server rendered, the server's own render CPU per frame (Blender's
render_pre/render_post, load about 9) was no higher than one process's (11.9 against 14.4 CPU
s), and the render settings in effect
(every scene.render, scene.cycles, image and view setting, the objects, threads, affinity,
nice, environment) were the same in both. The client's Dask was what ran: an idle in-process
worker wakes about 120 times a second (profiler every 10 ms, tick 20 ms, memory monitor
100 ms) for 6.6 % of a core, 10 times a second and 0.7 % with dask_cluster.QUIET_CONFIG (the
film client's setting since dc3a267). ``--frames 8 --repeat 1 --baseline-root e2d0a92`` after
it, under the heavy lock but at load 6.6-10.4 (neighbours' unlocked test suites): to the
last frame one process 312.2 s, 1 worker 409.1 s, 2 workers 373.4 s, the e2d0a92 1 worker
326.9 s; CPU s 127.3, 142.6 (1.12x), 134.8, 156.0 (1.23x). At that load the wall times are
noise (a frame took 37-50 s instead of 7.4 s); the CPU, 1.12x against e2d0a92's 1.23x, is the
part that says something. The client's own CPU between its first and last frame (/proc, 4
frames, local:1, nice 10, load about 8.5): e2d0a92 6.21 CPU s in 102 s (0.06 of a core), now
0.89 s in 110 s (0.008). The quiet figure is still to be taken.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "render"))

from conftest import image_pixels, room_geometry, write_path, write_ply  # noqa: E402


def children_cpu() -> float:
    """User + system CPU seconds of every child process waited for so far (and theirs)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def frames_of(folder: Path) -> list[Path]:
    return sorted(folder.glob("*/frame_*.png"))


def timed(cmd, out: Path, n_frames: int, n_workers: int) -> dict:
    """Run ``cmd`` (which renders into ``out``); its times, from its start (wall clock)."""
    cpu0 = children_cpu()
    t0 = time.time()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    t_exit = time.time() - t0
    cpu = children_cpu() - cpu0
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    frames = frames_of(out)
    if len(frames) != n_frames:
        raise SystemExit(f"{out}: {len(frames)} frames, expected {n_frames}")
    partial = [p.name for p in out.rglob(".*part*")]
    if partial:
        raise SystemExit(f"{out}: partial files left: {partial[:5]}")
    # A frame is finished when it is renamed into place (its sidecar is written before): that
    # rename sets the file's change time.
    done = sorted(max(p.stat().st_ctime, p.stat().st_mtime) - t0 for p in frames)
    k = min(n_workers, n_frames) - 1            # every worker has finished a frame
    steady = (done[-1] - done[k]) / (n_frames - 1 - k) if n_frames - 1 > k else float("nan")
    return {"last_frame": done[-1], "exit": t_exit, "first_frame": done[0], "steady": steady,
            "cpu": cpu, "frames": frames}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--input", type=Path, help="a scan or mesh (default: a generated 6 x 4 x 3 m room)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--baseline-root", type=Path, help="another checkout whose cluster path is timed too")
    args = ap.parse_args()
    if args.frames < 2:
        ap.error("--frames must be at least 2")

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

        runs = [("one movie.py process", movie(ROOT), [], 1),
                ("cluster, 1 local worker", movie(ROOT), ["--scheduler", "local:1"], 1),
                ("cluster, 2 local workers", movie(ROOT), ["--scheduler", "local:2"], 2)]
        if args.baseline_root:
            runs.append(("baseline: 1 local worker", movie(args.baseline_root.resolve()),
                         ["--scheduler", "local:1"], 1))
        results = {label: [] for label, *_ in runs}
        loads = [os.getloadavg()[0]]
        n_run = 0
        for i in range(args.repeat):
            order = runs[i % len(runs):] + runs[:i % len(runs)]
            for label, common, extra, n_workers in order:
                n_run += 1
                out = tmp / f"out-{n_run}"
                results[label].append(timed(common + ["--output", str(out)] + extra, out, args.frames,
                                            n_workers))
                loads.append(os.getloadavg()[0])
                print(f"  {label}: last frame {results[label][-1]['last_frame']:.1f} s "
                      f"(load {loads[-1]:.2f})", flush=True)

        # The same pixels as one process, frame for frame, in every run.
        reference = image_pixels(results[runs[0][0]][0]["frames"])
        for label, rs in results.items():
            for r in rs:
                for a, b, p in zip(reference, image_pixels(r["frames"]), r["frames"]):
                    if not np.array_equal(a, b):
                        raise SystemExit(f"{label}: {p.name} differs from the one-process render")

        best = {label: {key: min(r[key] for r in rs) for key in ("last_frame", "exit", "first_frame",
                                                                   "steady", "cpu")}
                for label, rs in results.items()}
        base = best[runs[0][0]]
        print(f"{args.frames} frames at {args.resolution}, {args.samples} spp, Cycles CPU, input "
              f"{scan.name}; best of {args.repeat}; 1-min load average {min(loads):.2f}-{max(loads):.2f}")
        print(f"{'run':26s} {'last frame':>10s} {'frames/min':>10s} {'ratio':>6s} {'exit':>6s} "
              f"{'1st frame':>9s} {'s/frame':>8s} {'CPU s':>7s} {'CPU ratio':>9s}")
        for label, b in best.items():
            print(f"{label:26s} {b['last_frame']:10.1f} {args.frames / b['last_frame'] * 60:10.2f} "
                  f"{b['last_frame'] / base['last_frame']:6.3f} {b['exit']:6.1f} {b['first_frame']:9.1f} "
                  f"{b['steady']:8.2f} {b['cpu']:7.1f} {b['cpu'] / base['cpu']:9.3f}")
        print("(last frame: seconds from the command's start to its last frame on disk; ratio: "
              "that against one process; exit: to the command's exit; s/frame: steady state)")
        one = best["cluster, 1 local worker"]
        print(f"cluster overhead on 1 worker: {(one['last_frame'] / base['last_frame'] - 1) * 100:+.1f} % "
              f"to the last frame, {(one['exit'] / base['exit'] - 1) * 100:+.1f} % to exit, "
              f"{(one['steady'] / base['steady'] - 1) * 100:+.1f} % per frame in steady state, "
              f"{(one['cpu'] / base['cpu'] - 1) * 100:+.1f} % CPU (goal: at most +10 % to the last frame)")
        if args.baseline_root:
            b = best["baseline: 1 local worker"]
            print(f"baseline ({args.baseline_root}) overhead on 1 worker: "
                  f"{(b['last_frame'] / base['last_frame'] - 1) * 100:+.1f} % to the last frame")


if __name__ == "__main__":
    main()
