"""A film rendered on a Dask cluster: the frames of every shot become tasks, each rendered by a
fresh Blender process on a worker, written atomically into the shared output folder.

The client (``render/movie.py --scheduler ...``) loads the inputs once, exactly as a
single-machine film does (:func:`.run.load_film`), and saves that scene as
``<output>/.cluster/scene.blend`` with every resolved camera path beside it. Each task then runs
``render/movie.py --input scene.blend --path <shot>.json --frames A-B`` in a process of its own
(``render_chunk`` in :mod:`.farm_task`): the film scene is dressed there from the saved scene in seconds, and
the frames are written and claimed by :mod:`.frames` as for any other process, so a task that
is lost with its worker leaves no partial frame and its retry on another worker renders only
what is still missing. When every frame exists the client makes each shot's contact sheet and
movie, and the whole film, once.

Dask (``dask``, ``distributed``) is optional: only this module imports it, inside the run.
``scheduler`` is a Dask address (``tcp://host:8786``) or ``local:N`` for a local cluster of N
worker processes. Workers need the output folder at the same path (a shared disk), and either
this Python with the bpy module and the ScanReel checkout at the same path, or a command given
as ``worker_command`` (for example ``blender -b --factory-startup --python-exit-code 1 -P
/shared/scanreel/render/movie.py --``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

import bpy

from ...formats.atomic import write_text
from ...formats.camera_path_file import write_path
from .frames import FilmReport, frame_digest, frame_path, is_complete, scene_signature
from .options import REPO_ROOT, FilmError, FilmOptions
from .run import (FilmResult, _encode_whole_film, dress_shot, film_metadata, finish_shot, frame_settings,
                  load_film, shot_frames)
from .outputs import write_json

MOVIE_SCRIPT = REPO_ROOT / "render" / "movie.py"
JOB_FOLDER = ".cluster"
TASK_RETRIES = 3           # a task lost with its worker, or failed, is tried again elsewhere


# The task a worker runs lives in farm_task.py, a standard-library-only file that the client sends
# to every worker (Client.upload_file) and imports under the same top-level name, so a worker
# needs neither ScanReel nor bpy importable to run it.
FARM_TASK_FILE = Path(__file__).with_name("farm_task.py")
FARM_TASK_MODULE = "scanreel_farm_task"


def farm_task():
    """:mod:`.farm_task` imported as the top-level module the workers get (see above)."""
    import importlib.util

    module = sys.modules.get(FARM_TASK_MODULE)
    if module is None:
        spec = importlib.util.spec_from_file_location(FARM_TASK_MODULE, FARM_TASK_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[FARM_TASK_MODULE] = module
    return module


# --------------------------------------------------------------------------- the client's side

def options_to_json(options: FilmOptions) -> dict:
    doc = dataclasses.asdict(options)
    for key, value in doc.items():
        if isinstance(value, Path):
            doc[key] = str(value)
        elif isinstance(value, tuple):
            doc[key] = list(value)
    return doc


def options_from_json(doc: dict) -> FilmOptions:
    """The :class:`FilmOptions` a client wrote with :func:`options_to_json`."""
    names = {f.name for f in dataclasses.fields(FilmOptions)}
    unknown = sorted(set(doc) - names)
    if unknown:
        raise FilmError(f"film options file: unknown option(s) {', '.join(unknown)}")
    doc = dict(doc)
    for key in ("output", "environment"):
        if doc.get(key) is not None:
            doc[key] = Path(doc[key])
    for key in ("resolution", "frames"):
        if doc.get(key) is not None:
            doc[key] = tuple(int(v) for v in doc[key])
    return FilmOptions(**doc)


def worker_prefix(worker_command: str | None = None) -> list[str]:
    """The command that starts ``render/movie.py`` on a worker, up to its own arguments: the
    given one, else this Blender executable (``-b -P``) or this Python with the bpy module."""
    if worker_command:
        return shlex.split(worker_command)
    if bpy.app.binary_path:                 # inside the Blender executable
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                "-P", str(MOVIE_SCRIPT), "--"]
    return [sys.executable, str(MOVIE_SCRIPT)]


def plan_tasks(shots, n_workers: int, frames_per_task: int | None = None):
    """Split the missing frames of every shot into tasks.

    ``shots``: [(shot name, FilmReport with the shot's frames and settings digests)]. Returns
    [(shot name, first, last, [frames])], each a run of consecutive frames of one shot (on the
    shot's frame grid). Frames already finished with these settings are left out, so a stopped
    film resumes with only what is missing. Without ``frames_per_task``, each worker gets about
    three tasks per shot: enough to balance and to retry little, few enough that starting
    Blender costs little.
    """
    tasks = []
    for name, report in shots:
        missing = report.missing
        if not missing:
            continue
        size = frames_per_task or max(1, math.ceil(len(missing) / (3 * max(n_workers, 1))))
        for i in range(0, len(missing), size):
            chunk = missing[i:i + size]
            tasks.append((name, chunk[0], chunk[-1], chunk))
    return tasks


def _connect(scheduler: str):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise FilmError("--scheduler needs Dask: pip install dask distributed "
                        "(or `make cluster-deps`)") from None
    if scheduler.startswith("local:"):
        try:
            n = int(scheduler.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise FilmError(f"scheduler {scheduler!r}: expected local:N with N >= 1 workers")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1")
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="20s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise FilmError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None


def run_film_on_cluster(inputs, path_files, options: FilmOptions, scheduler: str, progress=print,
                        demo_points=None, target_ratio: float = 0.25, worker_command: str | None = None,
                        frames_per_task: int | None = None, task_timeout: float | None = None) -> FilmResult:
    """Render a film's frames on a Dask cluster, then finish it (contact sheets, movies) here.

    Same inputs, paths, options and outputs as :func:`.run.run_film`; ``scheduler`` is a Dask
    address or ``local:N``. Prints one line per finished frame with an ETA across the cluster.
    Raises :class:`FilmError` when the scheduler cannot be reached or a task still fails after
    its retries (frames finished so far stay, and a rerun renders only the missing ones).
    """
    t_all = time.perf_counter()
    options.validate()
    client, cluster = _connect(scheduler)          # fail fast, before the inputs are loaded
    try:
        return _run(client, scheduler, t_all, inputs, path_files, options, progress, demo_points,
                    target_ratio, worker_command, frames_per_task, task_timeout)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run(client, scheduler, t_all, inputs, path_files, options, progress, demo_points, target_ratio,
         worker_command, frames_per_task, task_timeout) -> FilmResult:
    scene, paths, load_seconds = load_film(inputs, path_files, options, progress, demo_points, target_ratio)
    output = Path(options.output).resolve()
    job = output / JOB_FOLDER
    job.mkdir(parents=True, exist_ok=True)
    # The loaded scene, before any film dressing: each task dresses it as a single run does.
    blend = job / "scene.blend"
    tmp_blend = job / f".scene.part-{os.getpid()}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_blend), copy=True, compress=False)
    os.replace(tmp_blend, blend)
    worker_options = dataclasses.replace(options, output=output, contact_sheet=False, frames=None)
    write_text(job / "options.json", json.dumps(options_to_json(worker_options), indent=1))
    shots = []
    film_scene = None
    settings = frame_settings(options)
    for pf, path in paths:
        shot_file = job / f"{pf.stem}.json"
        write_path(path, shot_file)
        out_dir = output / pf.stem
        out_dir.mkdir(parents=True, exist_ok=True)
        write_path(path, out_dir / "camera_path.json")
        # Dressed here exactly as a task dresses the saved scene, so the settings digests that
        # decide which frames are finished are the ones the workers' frames carry.
        film_scene = dress_shot(scene, film_scene, path, options, progress)
        frames = shot_frames(path, options)
        signature = scene_signature(scene, settings)
        first, last = path.frame_range          # every frame of the path, for its movie
        report = FilmReport(out_dir=out_dir, frames=frames, fmt=options.format, signature=signature,
                            digests={f: frame_digest(scene, f, signature)
                                     for f in range(first, last + 1, options.frame_step)})
        shots.append((pf.stem, path, report, shot_file))

    _upload_task(client)
    render_chunk = farm_task().render_chunk
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    tasks = plan_tasks([(n, r) for n, _, r, _ in shots], n_workers, frames_per_task)
    files = {n: f for n, _, _, f in shots}
    prefix = worker_prefix(worker_command)
    n_frames = sum(len(t[3]) for t in tasks)
    progress(f"cluster {scheduler}: {n_workers} worker(s), {n_frames} frame(s) to render in "
             f"{len(tasks)} task(s)" + ("" if n_frames else ", nothing missing"))
    futures = {}
    for name, first, last, frames in tasks:
        command = prefix + ["--input", str(blend), "--path", str(files[name]), "--frames",
                            f"{first}-{last}", "--options-file", str(job / "options.json")]
        key = f"scanreel-frames-{name}-{first}-{last}-{os.getpid()}-{time.time_ns()}"
        futures[client.submit(render_chunk, command, task_timeout, key=key, pure=False,
                              retries=TASK_RETRIES)] = (name, frames)
    results, task_log = _watch(futures, shots, options, progress)

    reports = []
    for (name, path, report, _), (rendered, skipped) in zip(shots, results):
        # The film scene still holds the last shot's camera: each shot's digests were taken
        # before, with its own.
        report.rendered = rendered
        report.skipped = [f for f in report.frames if f not in set(rendered)]
        missing = report.missing
        if missing:
            raise FilmError(f"shot {name}: frames {missing[:10]} missing after the cluster run")
        report.contact_sheet, report.movie = finish_shot(path, options, report.out_dir, True, progress,
                                                         report)
        write_json(report.out_dir / "film.json", film_metadata(report, path, options))
        reports.append(report)
    if options.format == "mp4" and len(reports) > 1:
        _encode_whole_film(reports, [p for _, p, _, _ in shots], options.frame_step,
                           output / "film.mp4", progress)
    total = time.perf_counter() - t_all
    progress(f"film done on the cluster: {len(reports)} shot(s), {n_frames} frame(s) rendered, "
             f"{total:.1f} s total (load {load_seconds:.1f} s) -> {output}")
    # Which task rendered which frames, where: a frame rendered twice would show here.
    write_json(job / "tasks.json", {"scheduler": scheduler, "tasks": task_log})
    return FilmResult(reports, 0.0, load_seconds, total)


def _upload_task(client) -> None:
    """Send farm_task.py to every worker as the module ``scanreel_farm_task``."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / f"{FARM_TASK_MODULE}.py"
        shutil.copyfile(FARM_TASK_FILE, copy)
        client.upload_file(str(copy))


def _watch(futures: dict, shots, options: FilmOptions, progress) -> list:
    """Wait for the tasks, printing one line per frame as it appears in the output folders.

    Returns, per shot, (frames the tasks rendered, frames they found done), and one record per
    task (shot, frames, host, pid, seconds, rendered, skipped). Raises
    :class:`FilmError` when a task fails after its retries.
    """
    todo = {}
    for fut, (name, frames) in futures.items():
        todo.setdefault(name, set()).update(frames)
    reports = {n: r for n, _, r, _ in shots}
    total = sum(len(v) for v in todo.values())
    seen = 0
    t0 = time.perf_counter()
    pending = set(futures)
    rendered = {n: [] for n, _, _, _ in shots}
    skipped = {n: [] for n, _, _, _ in shots}
    task_log = []

    def poll():
        nonlocal seen
        for name, frames in todo.items():
            for f in sorted(frames):
                report = reports[name]
                if is_complete(frame_path(report.out_dir, f, options.format), report.digests.get(f)):
                    frames.discard(f)
                    seen += 1
                    elapsed = time.perf_counter() - t0
                    eta = elapsed / seen * (total - seen)
                    progress(f"frame {f} of {name} done ({seen}/{total}), cluster ETA "
                             f"{int(eta // 60)}m{int(eta % 60):02d}s")

    while pending:
        time.sleep(0.5)
        done = {fut for fut in pending if fut.done()}
        pending -= done
        for fut in done:
            name, frames = futures[fut]
            if fut.status == "error":
                exc = fut.exception()
                for other in pending:
                    other.cancel()
                raise FilmError(f"shot {name}, frames {frames[0]}-{frames[-1]}: task failed after "
                                f"{TASK_RETRIES} retries: {' '.join(str(exc).split())[:600]}")
            result = fut.result()
            task_log.append(dict(result, shot=name, frames=frames))
            rendered[name] += result["rendered"]
            skipped[name] += result["skipped"]
        poll()
    poll()
    return [(sorted(rendered[n]), sorted(skipped[n])) for n, _, _, _ in shots], task_log
