"""Film overhead benchmark: scene building and frame I/O against render time.

Goal (issue 6): scene building and I/O take under 5 % of render time at the default film
settings (``--quality film``: 1280x720, 64 samples, Cycles CPU). The peer is Blender's own
animation loop, ``bpy.ops.render.render(animation=True)`` on the same scene and frames: our
loop adds per-frame claims, temporary names, renames (and for EXR the header rewrite), so the
ratio ours / Blender's shows what resumability costs.

``--parts`` instead profiles the film's own frame loop (persistent data, as ``render/movie.py``
renders) by part, from Blender's render status messages (``bpy.app.handlers.render_stats``):
scene sync and BVH, path tracing with denoising, Blender's write-back and image save, and this
package's Python between frames (claims, checks, sidecars, renames). CPU seconds of the whole
process (all threads), so the figures hold on a shared machine where wall times do not::

    .venv/bin/python tests/bench/bench_film.py --parts --quality preview --mode mesh --frames 6 \
        [--scene /tmp/demo_film.blend] [--set cycles.denoising_quality=FAST ...]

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
    ap.add_argument("--parts", action="store_true",
                    help="profile the film's frame loop by part (CPU and wall seconds per frame)")
    ap.add_argument("--scene", default=None,
                    help="with --parts: a .blend of the meshed demo (bench_film_quality.py --build-only "
                         "saves one), instead of building the demo scan")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="OWNER.NAME=VALUE,...",
                    help="with --parts: scene settings after the film's own, e.g. "
                         "cycles.denoising_quality=FAST (repeatable: one profile each, base first)")
    args = ap.parse_args()
    if args.parts:
        return profile_parts(args)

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


#: Blender's render status messages that start each part of a frame, in order
_PART_STARTS = (("sync and BVH", "| Initializing"), ("path tracing + denoise", "| Sample 0/"),
                ("write-back + image save", "| Finished"))


def _set_scene_values(scene, spec: str) -> None:
    """``cycles.denoising_quality=FAST,render.image_settings.compression=0`` on ``scene``."""
    for item in filter(None, spec.split(",")):
        key, _, text = item.partition("=")
        *owners, name = key.strip().split(".")
        owner = scene
        for part in owners:
            owner = getattr(owner, part)
        current = getattr(owner, name)
        value = (text.strip().lower() == "true" if isinstance(current, bool)
                 else type(current)(text.strip()))
        setattr(owner, name, value)


def _parts_of(events) -> list[dict]:
    """Per frame: part -> (wall s, CPU s), from (perf_counter, process_time, status) events.
    The last part of a frame runs to Blender's "Time:" summary; "between frames" is from that
    summary to the next frame's first message (this package's Python and ``frame_set``)."""
    frames, cur, last = [], None, None
    for t, c, text in events:
        if text.endswith("| Initializing"):
            if cur is not None and last is not None:
                cur["between frames"] = (t - last[0], c - last[1])
            cur = {"_mark": ("sync and BVH", t, c)}
            frames.append(cur)
            last = None
            continue
        if cur is None:
            continue
        for name, start in _PART_STARTS[1:]:
            if start in text and "_mark" in cur and cur["_mark"][0] != name:
                prev, t0, c0 = cur["_mark"]
                cur[prev] = (t - t0, c - c0)
                cur["_mark"] = (name, t, c)
        if text.startswith("Time:") and "_mark" in cur:
            prev, t0, c0 = cur.pop("_mark")
            cur[prev] = (t - t0, c - c0)
            last = (t, c)
    return [{k: v for k, v in f.items() if not k.startswith("_")} for f in frames]


def profile_parts(args) -> int:
    """``--parts``: the film's frame loop (:func:`render_frames`) timed by part."""
    import statistics

    import bpy
    from addon.blender import film
    from addon.core import camera_path as cpath

    (w, h), samples, denoise, bounces, _ = film.QUALITY[args.quality]
    work = Path(tempfile.mkdtemp(prefix="bench_film_parts_"))
    try:
        options = film.FilmOptions(resolution=(w, h), samples=samples, denoise=denoise,
                                   max_bounces=bounces, format=args.format, mode=args.mode, output=work,
                                   device="CPU", denoise_quality=film.DENOISE_QUALITY[args.quality])
        if args.scene and Path(args.scene).is_file():
            bpy.ops.wm.open_mainfile(filepath=str(Path(args.scene).resolve()))
        else:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            film.build_demo_scene(options, n_points=args.demo_points, progress=lambda s: None)
        scene = bpy.context.scene
        path = cpath.read_path(args.path)
        film.build_film_scene(scene, path, options)
        events = []
        bpy.app.handlers.render_stats.append(
            lambda text: events.append((time.perf_counter(), time.process_time(), str(text))))
        start = path.frame_range[0]
        frames = list(range(start, start + args.frames))
        print(f"bench_film --parts: {args.quality} {w}x{h} {samples} spp, {bounces} bounce(s), denoise "
              f"{denoise} {options.denoise_quality}, {args.format}, bpy {bpy.app.version_string}; "
              f"median of frames 2..{len(frames)} (the first builds the BVH), seconds per frame")
        for k, spec in enumerate(["base"] + args.sets):
            film.configure_render(scene, options, path.fps)
            if spec != "base":
                _set_scene_values(scene, spec)
            events.clear()
            cpu0, t0 = time.process_time(), time.perf_counter()
            report = film.render_frames(scene, work / str(k), frames, args.format, progress=lambda s: None,
                                        settings={**film.frame_settings(options), "bench": spec})
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
            parts = _parts_of(events)[1:]
            names = [n for n, _ in _PART_STARTS] + ["between frames"]
            cells = []
            for name in names:
                got = [p[name] for p in parts if name in p]
                if got:
                    cells.append(f"{name} {statistics.median(g[1] for g in got):.3f} CPU "
                                 f"({statistics.median(g[0] for g in got):.3f} wall)")
            print(f"  {spec}: {len(report.rendered)} frames in {wall:.1f} s, {cpu:.1f} CPU s; " + "; ".join(cells),
                  flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
