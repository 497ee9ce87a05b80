"""The run of a film: one shot per camera path (frames, contact sheet, MP4), then the whole
film's MP4; :func:`run_film` is what ``render/movie.py`` calls."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import bpy

from ...core import camera_path as cpath
from ...formats.camera_path_file import write_path
from ...formats.mp4_join import join_mp4
from .frames import FilmReport, FrameWriteError, frame_path, is_complete, render_frames
from .inputs import build_demo_scene, camera_path_files, load_inputs
from .options import FilmError, FilmOptions, check_target_ratio
from .outputs import contact_sheet, encode_mp4, write_json
from .scene import apply_path, build_film_scene, resolve_for_scene, scene_site
from .render_settings import configure_render, device_description

# --------------------------------------------------------------------------- one shot

def shot_frames(path: cpath.CameraPath, options: FilmOptions) -> list[int]:
    """The frames of ``path`` to render: every ``frame_step``-th from its first frame, within
    ``options.frames``."""
    start, end = path.frame_range
    if options.frames is not None:
        start, end = max(start, options.frames[0]), min(end, options.frames[1])
        if end < start:
            raise FilmError(f"--frames {options.frames[0]}-{options.frames[1]} is outside the path's "
                            f"frames {path.frame_range[0]}-{path.frame_range[1]}")
    # Stay on the path's own frame grid so chunks and the movie agree on which frames exist.
    first = path.frame_range[0]
    return [f for f in range(first, end + 1, options.frame_step) if f >= start]


def finish_shot(path: cpath.CameraPath, options: FilmOptions, out_dir: Path, rendered_any: bool,
                progress=print, report: FilmReport | None = None) -> tuple[Path | None, Path | None]:
    """After a shot's frames: the contact sheet (when something new was rendered) and, for
    ``mp4``, the movie once every frame of the path is finished with these settings (the
    ``report``'s digests; without one, finished with any). Returns (contact sheet, movie)."""
    first, last = path.frame_range
    step = options.frame_step
    numbers = list(range(first, last + 1, step))
    all_frames = [frame_path(out_dir, f, options.format) for f in numbers]
    scene = bpy.context.scene
    finished = [is_complete(p, None if report is None else report.digest(scene, f))
                for f, p in zip(numbers, all_frames)]
    sheet = movie = None
    if options.contact_sheet and rendered_any:
        sheet = contact_sheet([p for p, ok in zip(all_frames, finished) if ok],
                              out_dir / "contact_sheet.png")
    if options.format == "mp4" and all(finished):
        movie = out_dir / f"{out_dir.name}.mp4"
        if rendered_any or not movie.is_file():
            progress(f"encoding {movie.name} ({len(all_frames)} frames, FFMPEG H.264)")
            encode_mp4(all_frames, movie, path.fps / step)
    return sheet, movie


def render_shot(scene, path: cpath.CameraPath, options: FilmOptions, out_dir: Path,
                progress=print) -> FilmReport:
    """Render one camera path's frames (within ``options.frames``), then the contact sheet and
    (for ``mp4``, once every frame of the path exists) the movie."""
    report = render_frames(scene, out_dir, shot_frames(path, options), options.format, progress,
                           settings=frame_settings(options))
    t0 = time.perf_counter()
    try:
        report.contact_sheet, report.movie = finish_shot(path, options, out_dir, bool(report.rendered),
                                                         progress, report)
    except OSError as exc:
        raise FrameWriteError(f"{out_dir}: the contact sheet or movie could not be written "
                              f"({exc.strerror or exc}); the frames are kept, rerun to retry") from None
    report.io_seconds += time.perf_counter() - t0
    rendered = report.seconds.values()
    mean = (sum(rendered) / len(report.seconds)) if report.seconds else 0.0
    progress(f"{out_dir.name}: {len(report.rendered)} rendered, {len(report.skipped)} skipped, "
             f"{report.total_seconds:.1f} s ({mean:.2f} s/frame)"
             + (f"; contact sheet {report.contact_sheet}" if report.contact_sheet else "")
             + (f"; movie {report.movie}" if report.movie else ""))
    return report


def frame_settings(options: FilmOptions) -> dict:
    """The options that decide a frame's pixels (not where or which frames are rendered), for
    the frames' settings digest (:func:`.frames.scene_signature`)."""
    from dataclasses import asdict

    settings = asdict(options)
    for key in ("output", "frames", "frame_step", "contact_sheet", "skip_existing"):
        settings.pop(key, None)
    env = options.environment
    if env is not None:
        try:
            st = Path(env).stat()
            settings["environment"] = [str(env), st.st_size, st.st_mtime_ns]
        except OSError:
            settings["environment"] = str(env)
    return settings


def film_metadata(report: FilmReport, path: cpath.CameraPath, options: FilmOptions) -> dict:
    return {"path": path.name, "frames": report.frames, "rendered": report.rendered,
            "skipped": report.skipped, "engine": options.engine, "samples": options.samples,
            "resolution": list(options.resolution), "format": options.format, "mode": options.mode,
            "seconds": {str(k): round(v, 3) for k, v in report.seconds.items()}}


@dataclass
class FilmResult:
    reports: list
    build_seconds: float
    load_seconds: float
    total_seconds: float

    @property
    def render_seconds(self) -> float:
        return sum(sum(r.seconds.values()) for r in self.reports)

    @property
    def io_seconds(self) -> float:
        return sum(r.io_seconds for r in self.reports)


def _encode_whole_film(reports, camera_paths, step: int, out_path: Path, progress=print) -> Path | None:
    """Join the shots, in path order, into one MP4 once every shot's movie exists: their movies
    joined without re-encoding (:func:`join_mp4`), else their frames encoded again."""
    if not all(r.movie for r in reports):
        progress(f"{out_path.name}: not written, some shots are incomplete")
        return None
    rates = {p.fps for p in camera_paths}
    if len(rates) > 1:
        progress(f"{out_path.name}: not written, the shots have different frame rates {sorted(rates)}")
        return None
    frames = []
    for report, path in zip(reports, camera_paths):
        first, last = path.frame_range
        frames += [frame_path(report.out_dir, f, "mp4") for f in range(first, last + 1, step)]
    # The shots' movies hold exactly these frames, encoded alike: put their compressed frames one
    # after another (milliseconds) instead of encoding every frame again (216 demo frames: about
    # 19 CPU s); encode only when they cannot be joined so (e.g. movies of another encoder).
    if join_mp4([r.movie for r in reports], out_path):
        progress(f"joined {out_path.name} ({len(frames)} frames from {len(reports)} shots, "
                 f"the shots' movies without re-encoding)")
        return out_path
    progress(f"encoding {out_path.name} ({len(frames)} frames from {len(reports)} shots)")
    return encode_mp4(frames, out_path, rates.pop() / step)


def is_generated(name) -> bool:
    """True for ``auto`` or a shot name (orbit, turntable, ...) that is not an existing file."""
    from ...core import shots

    return str(name) in ("auto",) + shots.SHOTS and not Path(name).is_file()


def prepare_paths(scene, paths, options: FilmOptions, progress=print) -> list:
    """Generate the ``auto``/named shots from the scene's scan, resolve relative (schema 2) paths
    against it, and tell which frames of each come too close to the scan (a warning: the film
    still renders). ``paths``: [(name, CameraPath or None)] -> [(name, resolved CameraPath)]."""
    from ...core import shots

    site = scene_site(scene)
    kind = shots.classify(site)
    out = []
    for pf, path in paths:
        if path is None:
            path = shots.make_shot(pf.name, site)
            article = "an" if str(kind)[:1].lower() in tuple("aeiou") else "a"
            progress(f"generated shot {pf.name}: {path.name} for {article} {kind} scan, {path.description}")
        path = resolve_for_scene(scene, path)
        report = shots.check_clearance(path, site)
        if not report.ok:
            progress(f"warning: {report.message(pf.stem)}")
        out.append((pf, path))
    return out


def load_film(inputs, path_files, options: FilmOptions, progress=print, demo_points=None,
              target_ratio: float = 0.25):
    """The first half of a film: check the options and paths, load the inputs (or the demo
    site) into the current scene and resolve every camera path against it.

    Returns ``(scene, [(path file or shot name, resolved CameraPath)], load seconds)``. Shared by
    :func:`run_film` and the cluster run (:mod:`.cluster`), which saves this scene once for
    its workers.
    """
    options.validate()
    check_target_ratio(target_ratio)
    paths = []
    for pf in camera_path_files(path_files):
        if is_generated(pf):
            paths.append((Path(str(pf)), None))                # made once the scan is loaded
        else:
            paths.append((Path(pf), cpath.read_path(pf)))      # fail on a bad path before any work
    t0 = time.perf_counter()
    inputs = [Path(p) for p in inputs or []]
    if not any(p.suffix.lower() == ".blend" for p in inputs):
        bpy.ops.wm.read_factory_settings(use_empty=True)
    if inputs:
        load_inputs(inputs, options, progress, target_ratio)
    else:
        build_demo_scene(options, n_points=demo_points, target_ratio=target_ratio, progress=progress)
    load_seconds = time.perf_counter() - t0
    scene = bpy.context.scene
    return scene, prepare_paths(scene, paths, options, progress), load_seconds


def dress_shot(scene, film_scene, path: cpath.CameraPath, options: FilmOptions, progress=print):
    """Dress the scene for one shot: the whole film scene for the first (``film_scene`` None),
    then only the camera keys and frame rate. Returns the :class:`FilmScene`."""
    t0 = time.perf_counter()
    if film_scene is None:
        film_scene = build_film_scene(scene, path, options)
        progress(f"scene: {film_scene.n_points_objects} point object(s), {film_scene.n_mesh_objects} "
                 f"mesh object(s), {len(film_scene.lights)} light(s), {options.engine} "
                 f"on {device_description(scene)} "
                 f"{options.resolution[0]}x{options.resolution[1]} {options.samples} spp "
                 f"({time.perf_counter() - t0:.2f} s)")
    else:
        apply_path(scene, film_scene.camera, path)
        configure_render(scene, options, path.fps)
    return film_scene


def run_film(inputs, path_files, options: FilmOptions, progress=print, demo_points=None,
             target_ratio: float = 0.25, finish: bool = True) -> FilmResult:
    """The whole film: load inputs (or the demo site), dress the scene, render every shot.

    Each camera path is one shot, rendered into ``options.output / <path stem>``. With
    ``finish=False`` only the frames are rendered (no contact sheet, movie or film.json): a
    cluster task renders its chunk so, and the client finishes the film once. Returns a
    :class:`FilmResult`; raises :class:`FilmError` (or a :class:`CameraPathError`) with a
    one-line message on bad input.
    """
    t_all = time.perf_counter()
    scene, paths, load_seconds = load_film(inputs, path_files, options, progress, demo_points,
                                           target_ratio)
    reports = []
    build_seconds = 0.0
    film_scene = None
    for pf, path in paths:
        t0 = time.perf_counter()
        film_scene = dress_shot(scene, film_scene, path, options, progress)
        build_seconds += time.perf_counter() - t0
        start, end = path.frame_range
        progress(f"shot {pf.stem}: frames {start}-{end} at {path.fps:g} fps")
        out_dir = Path(options.output) / pf.stem
        out_dir.mkdir(parents=True, exist_ok=True)
        if not finish:
            report = render_frames(scene, out_dir, shot_frames(path, options), options.format, progress,
                                   settings=frame_settings(options))
            reports.append(report)
            continue
        write_path(path, out_dir / "camera_path.json")      # what was filmed, in site coordinates
        report = render_shot(scene, path, options, out_dir, progress)
        try:
            write_json(report.out_dir / "film.json", film_metadata(report, path, options))
        except OSError as exc:
            raise FrameWriteError(f"{report.out_dir / 'film.json'}: could not be written "
                                  f"({exc.strerror or exc}); the frames are kept") from None
        reports.append(report)
    if finish and options.format == "mp4" and len(reports) > 1:
        _encode_whole_film(reports, [path for _, path in paths], options.frame_step,
                           Path(options.output) / "film.mp4", progress)
    total = time.perf_counter() - t_all
    n_rendered = sum(len(r.rendered) for r in reports)
    n_skipped = sum(len(r.skipped) for r in reports)
    progress(f"film done: {len(reports)} shot(s), {n_rendered} frame(s) rendered, {n_skipped} skipped, "
             f"{total:.1f} s total (load {load_seconds:.1f} s, build {build_seconds:.2f} s) -> {options.output}")
    return FilmResult(reports, build_seconds, load_seconds, total)
