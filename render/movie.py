"""Render a ScanReel film headless.

Runs both ways, with the arguments after ``--`` when present::

    blender -b --factory-startup --python-exit-code 1 -P render/movie.py -- [options]
    python render/movie.py [options]            # the bpy module (pip install bpy)

With no arguments it renders the demo film: the procedural theatre is scanned, imported,
meshed and simplified, then every path in ``camera_paths/`` is rendered at preview quality
into ``out/film/<path name>/``. Thin by design: all logic lives in ``addon.blender.film``.

Exit status: 0 when every requested frame is finished with the requested settings, 1 on bad
input (a one-line message), 2 on bad arguments (argparse), 3 when bpy is missing, 4 when a frame
could not be written (a full disk, an I/O error: the run stops there, every frame finished
before is kept and a rerun continues), 5 when frames are still missing after the run (e.g.
another process holding them failed).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def default_output() -> Path:
    """``out/film`` in a development checkout; for the installed extension, in the current folder
    (never inside the extension's own folder, which an update replaces)."""
    base = ROOT if (ROOT / ".git").exists() else Path.cwd()
    return base / "out" / "film"


def script_args(argv=None) -> list[str]:
    """The script's own arguments: after ``--``, or all of them in module mode."""
    argv = list(sys.argv if argv is None else argv)
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    # Inside the Blender executable (the rest is Blender's) bpy is loaded before any script
    # runs; it is not imported here, so that --scheduler local:N can start its workers'
    # Blenders before this process spends its first second importing bpy (start_local_servers).
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.binary_path:
        return []
    return argv[1:]


def _frames(text):
    m = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected A-B or A, got {text!r}")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) is not None else a
    if b < a:
        raise argparse.ArgumentTypeError(f"empty frame range {text!r}")
    return a, b


def _resolution(text):
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WxH such as 1280x720, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (4 <= w <= 16384 and 4 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"resolution {text!r} out of range (4..16384)")
    return w, h


def _positive_int(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="render/movie.py",
        description="Render keyframed flythroughs of laser scans (PNG, multilayer EXR, MP4). "
                    "No arguments: the demo film at preview quality into out/film/.")
    p.add_argument("--input", "-i", nargs="+", default=[], metavar="FILE",
                   help="scan files (.ptx .pts .e57 .ply .las ...), meshes (.ply with faces, .obj, "
                        ".stl, .glb) or one .blend; default: the demo theatre")
    p.add_argument("--path", "-p", nargs="+", default=[], metavar="JSON",
                   help="camera path file(s), one shot each, or a generated shot: auto (picked from "
                        "the data), orbit, turntable, walkthrough, flyover, tracking; default: auto with --input, "
                        "else every camera_paths/*.json (the demo film)")
    p.add_argument("--frames", type=_frames, metavar="A-B",
                   help="render only these frames (inclusive), e.g. to share a film between machines")
    p.add_argument("--quality", choices=("preview", "film", "final"),
                   help="preset for resolution/samples/bounces, every frame, denoised: preview 640x360 "
                        "1 spp 1 bounce, film 1280x720 10 spp 2 bounces, final 1920x1080 64 spp 8 bounces "
                        "(default: preview with no arguments, else film)")
    p.add_argument("--resolution", type=_resolution, metavar="WxH")
    p.add_argument("--samples", type=_positive_int, metavar="N", help="render samples per pixel")
    p.add_argument("--engine", type=str.upper, choices=("CYCLES", "EEVEE", "WORKBENCH"), default="CYCLES",
                   help="CYCLES (default), EEVEE, or WORKBENCH for quick previews")
    p.add_argument("--device", type=str.upper, default="AUTO",
                   choices=("AUTO", "CPU", "GPU", "OPTIX", "CUDA", "HIP", "METAL", "ONEAPI"),
                   help="Cycles device: AUTO (default) uses the GPU backend set in Blender's preferences, "
                        "else the first of OptiX, CUDA, HIP, Metal, oneAPI with a device, else the CPU; "
                        "GPU insists on one; or name the backend")
    p.add_argument("--denoise", action=argparse.BooleanOptionalAction, default=None,
                   help="OpenImageDenoise on the CPU (Cycles)")
    p.add_argument("--output", "-o", type=Path, default=default_output(), metavar="DIR",
                   help="output folder; each shot goes to DIR/<path name>/ (default out/film in the "
                        "repository, or in the current folder for the installed extension)")
    p.add_argument("--format", type=str.lower, choices=("png", "exr", "mp4"), default="png",
                   help="png frames, multilayer exr frames (beauty, depth, normal, camera matrices), "
                        "or mp4 (png frames, then an H.264 movie)")
    p.add_argument("--mode", type=str.lower, choices=("points", "mesh", "both"), default=None,
                   help="what to render of scan inputs (default: mesh for the demo, both otherwise)")
    p.add_argument("--up-axis", type=str.upper, choices=("AUTO", "Z", "Y", "X", "-Z", "-Y", "-X"),
                   default="AUTO", help="the inputs' axis that points up, turned to Blender's Z; "
                   "auto (default): for scans the axis their stations turn about (the Stanford "
                   "bunny's turntable: Y); for meshes, PLY and point lists without one, the side "
                   "a compact object rests on (a flat base; sites keep Z); else Z")
    p.add_argument("--exposure", type=float, default=0.0, help="exposure in stops (AgX view)")
    p.add_argument("--environment", type=Path, metavar="HDR",
                   help="HDR/EXR environment map (default: procedural sky)")
    p.add_argument("--environment-strength", type=float, default=1.0)
    p.add_argument("--sun-strength", type=float, default=3.0, help="sun strength, 0 for none")
    p.add_argument("--no-area-lights", action="store_true", help="no area lights under the top of the scene")
    p.add_argument("--area-power", type=float, default=40.0, help="area light power per m^2 (W)")
    p.add_argument("--point-radius", type=float, help="point radius in m (default: from the point spacing)")
    p.add_argument("--seed", type=int, default=0, help="Cycles sampling seed")
    p.add_argument("--bounces", type=int, metavar="N", help="Cycles max light bounces (default from --quality)")
    p.add_argument("--frame-step", type=_positive_int, metavar="N",
                   help="render every N-th frame (default 1: every frame, at the path's fps)")
    p.add_argument("--demo-points", type=_positive_int, metavar="N",
                   help="points in the demo scan (default: the demo site's own)")
    p.add_argument("--simplify-ratio", type=float, default=0.25,
                   help="fraction of triangles kept when meshing scan inputs")
    p.add_argument("--no-contact-sheet", action="store_true")
    p.add_argument("--transparent", action="store_true",
                   help="transparent background (alpha) where no scan is hit, for compositing")
    cluster = p.add_argument_group("cluster", "render the frames on a Dask cluster (pip install dask "
                                   "distributed); see the README")
    cluster.add_argument("--scheduler", metavar="ADDRESS",
                         help="Dask scheduler address (tcp://host:8786), or local:N for N local workers "
                              "(N Blender processes); the output folder must be shared with the workers")
    cluster.add_argument("--worker-command", metavar="CMD",
                         help="how a worker starts this script, e.g. \"blender -b --factory-startup "
                              "--python-exit-code 1 -P /shared/scanreel/render/movie.py --\" "
                              "(default: this Blender or Python, this checkout)")
    cluster.add_argument("--frames-per-task", type=_positive_int, metavar="N",
                         help="frames per cluster task (default: about three tasks per worker and shot)")
    # For cluster tasks and farm managers: the film options as a JSON file (written by the
    # cluster client; they replace the option arguments), and a JSON report of what was rendered.
    p.add_argument("--options-file", type=Path, help=argparse.SUPPRESS)
    # A cluster worker's render server: tasks as JSON lines on stdin (addon.blender.film.cluster.serve).
    p.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--report", type=Path, metavar="JSON",
                   help="write the frames rendered and skipped per shot to this JSON file")
    p.add_argument("--register", choices=("markers", "icp", "both"),
                   help="register the stations of each scan input first: sphere targets, ICP from "
                        "the file poses, or targets then ICP (prints the residual report)")
    p.add_argument("--marker-radius", type=float, default=0.2, metavar="M",
                   help="radius of the sphere targets for --register (m)")
    p.add_argument("--register-report", action="store_true",
                   help="with --register, write <scan>.registration.json beside each scan")
    return p


def options_from_args(args):
    from addon.blender.film import DENOISE_QUALITY, QUALITY, FilmOptions

    quality = args.quality or ("preview" if not args.input and not args.path else "film")
    resolution, samples, denoise, bounces, step = QUALITY[quality]
    return FilmOptions(
        engine=args.engine, device=args.device, denoise_quality=DENOISE_QUALITY[quality], samples=args.samples or samples, resolution=args.resolution or resolution,
        denoise=denoise if args.denoise is None else args.denoise, output=args.output,
        format=args.format, mode=args.mode or ("mesh" if not args.input else "both"),
        frames=args.frames, exposure=args.exposure, environment=args.environment,
        environment_strength=args.environment_strength, sun_strength=args.sun_strength,
        area_lights=not args.no_area_lights, area_power=args.area_power,
        point_radius=args.point_radius, seed=args.seed, max_bounces=args.bounces if args.bounces is not None
        else bounces, frame_step=args.frame_step or step, contact_sheet=not args.no_contact_sheet,
        transparent=args.transparent,
        register=args.register, marker_radius=args.marker_radius, register_report=args.register_report,
        up_axis=args.up_axis.lower() if args.up_axis == "AUTO" else args.up_axis)


def write_report(path: Path, result) -> None:
    """What this run rendered and found done, per shot, as JSON (atomically)."""
    from addon.formats.atomic import write_text

    doc = {"rendered": sorted(f for r in result.reports for f in r.rendered),
           "skipped": sorted(f for r in result.reports for f in r.skipped),
           "shots": [{"folder": str(r.out_dir), "rendered": r.rendered, "skipped": r.skipped}
                     for r in result.reports]}
    write_text(path, json.dumps(doc, indent=1))


def start_local_servers(args) -> None:
    """``--scheduler local:N`` with the bpy module: start the N workers' Blender render servers
    first of all, before this process imports bpy, Dask and the film, so that they start while
    it loads; its local workers (threads of this process) take them. See
    addon/blender/film/cluster.py; inside Blender, bpy is loaded already and the workers warm
    their own."""
    kind, _, n = (args.scheduler or "").partition(":")
    if kind != "local" or not n.isdigit() or int(n) < 1 or args.serve or "bpy" in sys.modules:
        return
    import shlex

    from addon.core.dask_cluster import import_file   # standard library only, as farm_task.py

    # Under the module name the file declares, as cluster.farm_task() imports it, so its local
    # workers find these servers.
    module = import_file(ROOT / "addon" / "blender" / "film" / "farm_task.py")
    prefix = (shlex.split(args.worker_command) if args.worker_command
              else [sys.executable, str(ROOT / "render" / "movie.py")])     # cluster.worker_prefix()
    module.start_servers(prefix, int(n))


def needs_meshing(inputs) -> bool:
    """Whether this film meshes a scan (the demo, or any input that is not a mesh or a .blend):
    only then is the simplifier's background compile worth a core. Decided before bpy loads."""
    from addon.formats.mesh_files import MESH_IMPORTERS
    from addon.formats.ply import ply_has_faces
    if not inputs:
        return True
    for name in inputs:
        path = Path(name)
        suffix = path.suffix.lower()
        mesh = suffix == ".blend" or suffix in MESH_IMPORTERS or (suffix == ".ply" and ply_has_faces(path))
        if not mesh:
            return True
    return False


def main(argv=None) -> int:
    args = build_parser().parse_args(script_args(argv))
    start_local_servers(args)
    meshes_a_scan = needs_meshing(args.input)
    if (not args.serve and args.options_file is None and args.simplify_ratio < 1.0
            and meshes_a_scan):
        # the first film after an install compiles the simplifier (about a minute): a child
        # process fills numba's cache while this one loads Blender, scans and meshes, and
        # reconstruct() waits for it before simplifying (a second or two when already cached)
        from addon.core import warmup
        warmup.compile_in_background(["quadric"])
    try:
        import bpy  # noqa: F401
    except ImportError:
        print("movie.py: error: bpy is not available; run inside Blender "
              "(blender -b -P render/movie.py -- ...) or install the bpy module", file=sys.stderr)
        return 3
    from addon.blender import film

    if args.serve:
        from addon.blender.film import cluster
        return cluster.serve()
    try:
        options = options_from_args(args)
        paths = args.path or (["auto"] if args.input else [])
        progress = lambda s: print(s, flush=True)      # noqa: E731
        if args.options_file is not None:              # a cluster task: frames only
            from addon.blender.film import cluster
            options = cluster.options_from_json(json.loads(args.options_file.read_text(encoding="utf-8")))
            options.frames = args.frames
            result = film.run_film(args.input, paths, options, progress=progress, finish=False)
        elif args.scheduler:
            from addon.blender.film import cluster
            result = cluster.run_film_on_cluster(
                args.input, paths, options, args.scheduler, progress=progress,
                demo_points=args.demo_points, target_ratio=args.simplify_ratio,
                worker_command=args.worker_command, frames_per_task=args.frames_per_task)
        else:
            result = film.run_film(args.input, paths, options, progress=progress,
                                   demo_points=args.demo_points, target_ratio=args.simplify_ratio)
        if args.report is not None:
            write_report(args.report, result)
    except film.FrameWriteError as exc:
        print(f"movie.py: error: {' '.join(str(exc).split())}", file=sys.stderr, flush=True)
        return 4
    except (ValueError, OSError, RuntimeError) as exc:   # FilmError, CameraPathError, ScanFormatError, bpy
        print(f"movie.py: error: {' '.join(str(exc).split())}", file=sys.stderr, flush=True)
        return 1
    missing = [f for r in result.reports for f in r.missing]
    if missing:
        print(f"movie.py: error: {len(missing)} frames missing after the run: {missing[:10]}",
              file=sys.stderr)
        return 5
    return 0


if __name__ == "__main__":
    sys.exit(main())
