"""Film overhead benchmark: scene building and frame I/O against render time.

Goal (issue 6): scene building and I/O take under 5 % of render time at the default film
settings (``--quality film``: 1280x720, 64 samples, Cycles CPU). The peer is Blender's own
animation loop, ``bpy.ops.render.render(animation=True)`` on the same scene and frames: our
loop adds per-frame claims, temporary names, renames (and for EXR the header rewrite), so the
ratio ours / Blender's shows what resumability costs.

Run as a plain script (not collected by pytest)::

    .venv/bin/python tests/bench/bench_film.py [--frames 2] [--quality film] [--format png]
                                               [--mode points] [--demo-points 300000]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1)
    ap.add_argument("--quality", default="film", choices=("preview", "film", "final"))
    ap.add_argument("--format", default="png", choices=("png", "exr"))
    ap.add_argument("--mode", default="points", choices=("points", "mesh", "both"))
    ap.add_argument("--demo-points", type=int, default=300_000)
    ap.add_argument("--path", default=str(ROOT / "camera_paths" / "stalls_crane.json"))
    args = ap.parse_args()

    import bpy
    from addon.blender import film
    from addon.core import camera_path as cpath

    (w, h), samples, denoise, bounces, _ = film.QUALITY[args.quality]
    work = Path(tempfile.mkdtemp(prefix="bench_film_"))
    options = film.FilmOptions(resolution=(w, h), samples=samples, denoise=denoise, max_bounces=bounces,
                               format=args.format, mode=args.mode, output=work)
    quiet = lambda s: None  # noqa: E731

    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.perf_counter()
    film.build_demo_scene(options, n_points=args.demo_points, progress=quiet)
    t_load = time.perf_counter() - t0
    scene = bpy.context.scene
    path = cpath.read_path(args.path)
    t0 = time.perf_counter()
    film.build_film_scene(scene, path, options)
    t_build = time.perf_counter() - t0
    start = path.frame_range[0]
    frames = list(range(start, start + args.frames))
    n_points = sum(len(o.data.vertices) for o in film.film_objects(scene)[0])

    # Both loops rebuild the render data every frame (no persistent data), so neither profits
    # from running second.
    scene.render.use_persistent_data = False

    # Peer: Blender's animation loop, same scene and frames.
    scene.frame_start, scene.frame_end = frames[0], frames[-1]
    scene.render.filepath = str(work / "peer" / "frame_####") + (".png" if args.format == "png" else ".exr")
    t0 = time.perf_counter()
    bpy.ops.render.render(animation=True)
    t_peer = time.perf_counter() - t0

    t0 = time.perf_counter()
    report = film.render_frames(scene, work / "ours", frames, args.format, progress=quiet)
    t_ours = time.perf_counter() - t0
    t1 = time.perf_counter()
    film.contact_sheet([film.frame_path(work / "ours", f, args.format) for f in frames],
                       work / "ours" / "contact_sheet.png")
    t_sheet = time.perf_counter() - t1
    render = sum(report.seconds.values())
    io = report.io_seconds + t_sheet
    loop_overhead = t_ours - render - report.io_seconds

    print(f"bench_film: {args.quality} {w}x{h} {samples} spp, {args.format}, {args.mode}, "
          f"{n_points:,} points, {len(frames)} frames, bpy {bpy.app.version_string}")
    print(f"  input (demo scan read + objects, not film work): {t_load:8.2f} s")
    print(f"  scene build (materials, points, lights, camera keys): {t_build:8.3f} s")
    print(f"  render (ours, sum of frames):                 {render:8.2f} s  ({render / len(frames):.2f} s/frame)")
    print(f"  frame I/O (rename, EXR header) + contact sheet: {io:8.3f} s")
    print(f"  other loop overhead (frame_set, claims):      {loop_overhead:8.3f} s")
    share = (t_build + io + max(loop_overhead, 0)) / render
    print(f"  build + I/O + overhead = {100 * share:.2f} % of render time (goal < 5 %)")
    print(f"  ours {t_ours:.2f} s vs Blender animation render {t_peer:.2f} s: ratio {t_ours / t_peer:.3f}")
    shutil.rmtree(work, ignore_errors=True)
    return 0 if share < 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
