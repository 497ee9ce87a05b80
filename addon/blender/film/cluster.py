"""A film rendered on a Dask cluster: the frames of every shot become tasks, each rendered by a
fresh Blender process on a worker, written atomically into the shared output folder.

The client (``render/movie.py --scheduler ...``) loads the inputs once, exactly as a
single-machine film does (:func:`.run.load_film`), and saves that scene as
``<output>/.cluster/scene.blend`` with every resolved camera path beside it. Each task is a run
of frames of one shot (``render_task`` in :mod:`.farm_task`), rendered by a Blender process the
worker keeps between tasks (``render/movie.py --serve``, :func:`serve`): it loads the saved
scene once and dresses it for each shot as a single run does, so a task costs its frames, not a
Blender start and a scene load. The start is hidden: the workers start those Blenders while the
client is still loading the film (``local:N``: movie.py starts them before it imports bpy,
:func:`.farm_task.start_servers`), and the client has them load and dress the scene as soon as
it is saved (:func:`.farm_task.preload`), while it dresses its own copy and plans. The frames
are written and claimed by :mod:`.frames` as for any other process, so a task that is lost
with its worker leaves no partial frame and its retry on another worker renders only what is
still missing. When every frame exists the client makes each shot's contact sheet and movie,
and the whole film, once.

Dask (``dask``, ``distributed``) is optional: only this module imports it, inside the run.
``scheduler`` is a Dask address (``tcp://host:8786``) or ``local:N`` for a local cluster of N
workers (threads of the client, each rendering in a Blender process of its own). Workers need the output folder at the same path (a shared disk), and either
this Python with the bpy module and the ScanReel checkout at the same path, or a command given
as ``worker_command`` (for example ``blender -b --factory-startup --python-exit-code 1 -P
/shared/scanreel/render/movie.py --``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import select
import shlex
import sys
import time
from pathlib import Path

import bpy

from ...core import dask_cluster
from ...formats.atomic import write_text
from ...core.camera_path import read_path
from ...formats.camera_path_file import write_path
from .frames import FilmReport, frame_digest, frame_path, is_complete, render_frames, scene_signature
from .options import REPO_ROOT, FilmError, FilmOptions
from .run import (FilmResult, _encode_whole_film, dress_shot, film_metadata, finish_shot, frame_settings,
                  load_film, prepare_paths, shot_frames)
from .outputs import write_json

MOVIE_SCRIPT = REPO_ROOT / "render" / "movie.py"
JOB_FOLDER = ".cluster"
TASK_RETRIES = 3           # a task lost with its worker, or failed, is tried again elsewhere


# The task a worker runs lives in farm_task.py, a standard-library-only file that the client sends
# to every worker (Client.upload_file) and imports under the same top-level name (the file's own
# MODULE_NAME, see dask_cluster.module_name), so a worker needs neither ScanReel nor bpy
# importable to run it.
FARM_TASK_FILE = Path(__file__).with_name("farm_task.py")


def farm_task():
    """:mod:`.farm_task` imported as the top-level module the workers get (see above)."""
    return dask_cluster.import_file(FARM_TASK_FILE)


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
    three tasks per shot: enough to balance and to retry little. A worker's Blender starts and
    loads the scene once (:func:`serve`), so every task after its first costs only the dressing
    of its shot.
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
    """``(Client, LocalCluster or None)``. ``local:N`` is N worker threads in this process: each
    renders in a Blender process of its own anyway (its server), and a thread needs no
    interpreter started and no Dask imported before the first server can start (5-10 s on 2
    busy cores). Quiet (:data:`~addon.core.dask_cluster.QUIET_CONFIG`): with Dask's defaults
    this process, waiting beside its Blenders, woke about 120 times a second."""
    try:
        return dask_cluster.connect(scheduler, processes=False, quiet=True)
    except ImportError:
        raise FilmError("--scheduler needs Dask: pip install dask distributed "
                        "(or `make cluster-deps`)") from None
    except dask_cluster.SchedulerError as exc:
        raise FilmError(str(exc)) from None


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
    prefix = worker_prefix(worker_command)
    started = {}
    if scheduler.startswith("local:"):
        _local_workers(scheduler)                  # a malformed local:N fails before any work
        # The local cluster starts, and its workers start their Blenders, while the inputs load.
        from concurrent.futures import ThreadPoolExecutor
        pool = ThreadPoolExecutor(1, thread_name_prefix="scanreel-cluster-start")
        pending = pool.submit(_start, scheduler, prefix)
        pool.shutdown(wait=False)
    else:
        pending = None
        started["client"] = _start(scheduler, prefix)   # fail fast, before the inputs are loaded

    def get_client():
        if "client" not in started:
            started["client"] = pending.result()
        return started["client"][0]

    try:
        return _run(get_client, scheduler, t_all, inputs, path_files, options, progress, demo_points,
                    target_ratio, prefix, frames_per_task, task_timeout)
    finally:
        if "client" not in started and pending is not None:
            try:
                started["client"] = pending.result()
            except Exception:                      # noqa: BLE001 - the run's own error wins
                pass
        if "client" in started:
            client, cluster = started["client"]
            try:
                if cluster is None:                # a shared cluster: free the workers' Blenders
                    client.run(farm_task().stop_servers)
                else:
                    # A local cluster's workers are threads of this process: end their Blenders
                    # here and wait for them, rather than leave them to die with this process.
                    farm_task().stop_servers()
            except Exception:                      # noqa: BLE001 - best effort while closing
                pass
            client.close()
            if cluster is not None:
                cluster.close()


def _local_workers(scheduler: str) -> int | None:
    """N of ``local:N`` (None for an address); raises :class:`FilmError` unless N >= 1."""
    try:
        return dask_cluster.local_workers(scheduler)
    except dask_cluster.SchedulerError as exc:
        raise FilmError(str(exc)) from None


def _start(scheduler: str, prefix) -> tuple:
    """Connect, send the task module, and have every worker start its render server now."""
    client, cluster = _connect(scheduler)
    try:
        dask_cluster.upload(client, FARM_TASK_FILE)
        client.run(farm_task().warm, prefix, wait=False)
    except BaseException:
        client.close()
        if cluster is not None:
            cluster.close()
        raise
    return client, cluster


def _preload(get_client, scheduler: str, prefix, task: dict) -> None:
    """Ask the workers' idle servers to load the saved scene (:func:`.farm_task.preload`): a
    local cluster's here and now (its workers are threads of this process, and servers that
    movie.py started before Dask need no Dask), a shared cluster's through the scheduler."""
    if scheduler.startswith("local:"):
        farm_task().preload(prefix, task)
    else:
        get_client().run(farm_task().preload, prefix, task)     # a write to each server: ms


def _run(get_client, scheduler, t_all, inputs, path_files, options, progress, demo_points, target_ratio,
         prefix, frames_per_task, task_timeout) -> FilmResult:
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
    shot_files = []
    for pf, path in paths:
        shot_files.append(job / f"{pf.stem}.json")
        write_path(path, shot_files[-1])
    if shot_files:
        # The workers' Blenders load and dress the scene now, while this process dresses its
        # own and plans the tasks: their first task renders at once.
        _preload(get_client, scheduler, prefix, {"input": str(blend), "path": str(shot_files[0]),
                                                 "options_file": str(job / "options.json")})
    shots = []
    film_scene = None
    settings = frame_settings(options)
    for (pf, path), shot_file in zip(paths, shot_files):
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

    client = get_client()
    render_task = farm_task().render_task
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    tasks = plan_tasks([(n, r) for n, _, r, _ in shots], n_workers, frames_per_task)
    files = {n: f for n, _, _, f in shots}
    n_frames = sum(len(t[3]) for t in tasks)
    progress(f"cluster {scheduler}: {n_workers} worker(s), {n_frames} frame(s) to render in "
             f"{len(tasks)} task(s)" + ("" if n_frames else ", nothing missing"))
    futures = {}
    for name, first, last, frames in tasks:
        task = {"input": str(blend), "path": str(files[name]), "frames": [first, last],
                "options_file": str(job / "options.json")}
        key = f"scanreel-frames-{name}-{first}-{last}-{os.getpid()}-{time.time_ns()}"
        futures[client.submit(render_task, prefix, task, task_timeout, key=key, pure=False,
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


# --------------------------------------------------------------------------- the worker's side

def serve(stdin=None, stdout=None, idle_seconds: float | None = None) -> int:
    """``render/movie.py --serve``: render the tasks a worker sends, one JSON line each.

    A task is ``{"input": scene.blend, "path": shot.json, "frames": [first, last],
    "options_file": options.json}`` (as :func:`run_film_on_cluster` writes them). The saved
    scene is loaded once and again only when the file or the options change; it is dressed for
    each shot (:func:`.run.dress_shot`, as a single run does for its shots) and each task
    renders the frames still missing (:func:`.frames.render_frames`). A line ``{"preload":
    task without frames}`` loads and dresses the scene ahead of the tasks, with no reply (a
    worker sends it as soon as the client has saved the scene). After each task one
    line ``SCANREEL-TASK-DONE {"rendered": [...], "skipped": [...]}`` goes to stdout; a task that
    fails writes ``SCANREEL-TASK-FAILED <message>`` and ends the server (exit 1), so a retry
    starts from a fresh one. Returns 0 at end of input or after ``idle_seconds`` without a task.
    """
    fm = farm_task()
    stdin = stdin or sys.stdin
    stdout = stdout or sys.stdout
    idle_seconds = fm.IDLE_SECONDS if idle_seconds is None else idle_seconds
    state = {}
    print(fm.READY, file=stdout, flush=True)
    lines = _stdin_lines(idle_seconds) if stdin is sys.stdin else iter(stdin.readline, "")
    for line in lines:
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
            if "preload" in doc:                   # the scene, before any task: no reply
                _serve_scene(doc["preload"], state)
                continue
            done = _serve_task(doc, state)
        except Exception as exc:                   # noqa: BLE001 - reported to the worker, then exit
            print("\n" + fm.FAILED + " ".join(f"{type(exc).__name__}: {exc}".split())[:1500],
                  file=stdout, flush=True)
            return 1
        print("\n" + fm.DONE + json.dumps(done), file=stdout, flush=True)
    return 0


def _stdin_lines(idle_seconds: float):
    """This process's stdin, line by line, until its end or ``idle_seconds`` without a line.
    Read from the descriptor itself: ``select`` cannot see lines that ``sys.stdin`` has
    buffered already, and a worker sends the scene's preload and the first task together."""
    fd = sys.stdin.fileno()
    buf = b""
    while True:
        while b"\n" not in buf:
            if not select.select([fd], [], [], idle_seconds)[0]:
                return
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                if buf:
                    yield buf.decode("utf-8", "replace")
                return
            buf += chunk
        line, buf = buf.split(b"\n", 1)
        yield line.decode("utf-8", "replace") + "\n"


def _serve_task(task: dict, state: dict) -> dict:
    """One task's frames: ``{"rendered", "skipped", "scene_ready"}``, ``scene_ready`` when the
    scene was loaded and dressed for it before it came (a preload or an earlier task)."""
    progress = lambda s: print(s, flush=True)      # noqa: E731
    state["changed"] = False
    scene, path, options = _serve_scene(task, state)
    ready = not state["changed"]
    if not task.get("dress", True):
        out_dir = Path(task["out_dir"])
        out_dir.mkdir(parents=True, exist_ok=True)
        report = render_frames(scene, out_dir, [int(f) for f in task["frame_list"]],
                               options.format, progress, settings=frame_settings(options))
        return {"rendered": report.rendered, "skipped": report.skipped, "scene_ready": ready}
    options = dataclasses.replace(options, frames=tuple(int(f) for f in task["frames"]))
    out_dir = Path(options.output) / Path(task["path"]).stem
    out_dir.mkdir(parents=True, exist_ok=True)
    report = render_frames(scene, out_dir, shot_frames(path, options), options.format, progress,
                           settings=frame_settings(options))
    return {"rendered": report.rendered, "skipped": report.skipped, "scene_ready": ready}


def _serve_scene(task: dict, state: dict) -> tuple:
    """The server's scene, loaded (once per saved scene and options) and dressed for the shot
    of ``task``: ``(scene, resolved CameraPath or None, FilmOptions)``. A preload (the client's,
    as soon as it has saved the scene) runs only this, so the first task renders at once."""
    progress = lambda s: print(s, flush=True)      # noqa: E731
    blend = Path(task["input"])
    options_text = Path(task["options_file"]).read_text(encoding="utf-8")
    stat = blend.stat()
    key = (str(blend), stat.st_mtime_ns, stat.st_size, options_text, bool(task.get("dress", True)))
    if not task.get("dress", True):
        # A scene saved by the Film panel, dressed and configured already: rendered as it is.
        if state.get("key") != key:
            state.clear()
            bpy.ops.wm.open_mainfile(filepath=str(blend))
            state.update(key=key, options=options_from_json(json.loads(options_text)), changed=True)
        return bpy.context.scene, None, state["options"]
    path_file = Path(task["path"])
    st = path_file.stat()
    path_key = (str(path_file), st.st_mtime_ns, st.st_size)
    if state.get("key") != key:
        options = options_from_json(json.loads(options_text))
        state.clear()
        scene, paths, _ = load_film([blend], [path_file], options, progress)
        state.update(key=key, scene=scene, options=options, film_scene=None, paths={path_key: paths[0][1]},
                     changed=True)
    scene = state["scene"]
    if path_key not in state["paths"]:
        # Resolved once per shot: the clearance check samples the whole scan.
        resolved = prepare_paths(scene, [(path_file, read_path(path_file))], state["options"], progress)
        state["paths"][path_key] = resolved[0][1]
    path = state["paths"][path_key]
    if state.get("dressed") != path_key:
        # Dressed again only for another shot: the dressing does not depend on the frames.
        state["film_scene"] = dress_shot(scene, state["film_scene"], path, state["options"], progress)
        state.update(dressed=path_key, changed=True)
    return scene, path, state["options"]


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


# --------------------------------------------------------------------------- from the Film panel

class ClusterFilmJob:
    """Render Film with a scheduler: the current scene, as it is, on a Dask cluster.

    Blender's session stays free: :meth:`start` saves a copy of the scene (already dressed and
    configured for the film) as ``<out_dir>/.cluster/scene.blend``, plans the missing frames
    into tasks and starts ``farm_task.py PLAN.json`` (:func:`.farm_task.run_plan`) as a
    subprocess of this Python, which needs Dask but not bpy. :meth:`poll` reads its lines and
    counts the finished frames on disk (for a progress bar); :meth:`finish` checks that every
    frame exists and makes the contact sheet and movie here; :meth:`stop` ends the client (the
    frames rendered so far stay, and Render Film again renders only what is missing).
    """

    def __init__(self, scene, path, options: FilmOptions, out_dir: Path, frames, scheduler: str,
                 frames_per_task: int | None = None, progress=print):
        self.scene, self.path, self.options = scene, path, options
        self.out_dir, self.frames = Path(out_dir), list(frames)
        self.scheduler = scheduler.strip()
        self.frames_per_task = frames_per_task
        self.progress = progress
        self.proc = None
        self.error = None
        self.task_log = []
        self.tail = []
        self._waiting = []

    def start(self) -> int:
        """Save the scene, write the plan, start the client. Returns the frames to render.
        Raises :class:`FilmError` (no Dask, a malformed address)."""
        import importlib.util
        import queue
        import subprocess
        import threading

        if not self.scheduler:
            raise FilmError("no scheduler address given")
        if importlib.util.find_spec("distributed") is None:
            raise FilmError("a cluster film needs Dask in Blender's Python: pip install dask distributed")
        n_workers = 0
        if self.scheduler.startswith("local:"):
            n_workers = _local_workers(self.scheduler)
        elif "://" not in self.scheduler and ":" not in self.scheduler:
            raise FilmError(f"scheduler {self.scheduler!r}: expected tcp://HOST:PORT or local:N")
        job = self.out_dir / JOB_FOLDER
        job.mkdir(parents=True, exist_ok=True)
        blend = job / "scene.blend"
        tmp_blend = job / f".scene.part-{os.getpid()}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_blend), copy=True, compress=False)
        os.replace(tmp_blend, blend)
        options = self.options
        signature = scene_signature(self.scene, frame_settings(options))
        first, last = self.path.frame_range
        self.report = FilmReport(out_dir=self.out_dir, frames=self.frames, fmt=options.format,
                                 signature=signature,
                                 digests={f: frame_digest(self.scene, f, signature)
                                          for f in range(first, last + 1, options.frame_step)})
        worker_options = dataclasses.replace(options, output=self.out_dir, contact_sheet=False, frames=None)
        options_file = job / "options.json"
        write_text(options_file, json.dumps(options_to_json(worker_options), indent=1))
        # Without a worker count (a remote scheduler), plan for a small studio's four machines.
        tasks = plan_tasks([("film", self.report)], n_workers or 4, self.frames_per_task)
        stamp = f"{os.getpid()}-{time.time_ns()}"
        # The scene part of every task: each worker's servers load it before the first task
        # is submitted (farm_task.run_plan), as movie.py --scheduler's are preloaded.
        scene_task = {"input": str(blend), "options_file": str(options_file), "dress": False}
        plan = {"scheduler": self.scheduler, "prefix": worker_prefix(), "retries": TASK_RETRIES,
                "timeout": None, "preload": scene_task,
                "tasks": [{"key": f"scanreel-frames-{a}-{b}-{stamp}",
                           "task": dict(scene_task, frames=[a, b], frame_list=chunk,
                                        out_dir=str(self.out_dir))}
                          for _, a, b, chunk in tasks]}
        plan_file = job / "plan.json"
        write_text(plan_file, json.dumps(plan, indent=1))
        self._waiting = [f for _, _, _, chunk in tasks for f in chunk]
        self.n_todo = len(self._waiting)
        if not tasks:
            return 0
        self._lines = queue.Queue()
        self.proc = subprocess.Popen([sys.executable, str(FARM_TASK_FILE), str(plan_file)], cwd=str(job),
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)

        def pump(stream, lines):
            for line in stream:
                lines.put(line.rstrip("\n"))

        threading.Thread(target=pump, args=(self.proc.stdout, self._lines), daemon=True).start()
        self.progress(f"cluster {self.scheduler}: {self.n_todo} frame(s) in {len(tasks)} task(s)")
        return self.n_todo

    @property
    def n_done(self) -> int:
        return self.n_todo - len(self._waiting)

    def poll(self) -> bool:
        """Read the client's output and look for finished frames; False once the client ended."""
        import queue

        fm = farm_task()
        while True:
            try:
                line = self._lines.get_nowait()
            except (queue.Empty, AttributeError):
                break
            kind, text = fm.marker(line)
            if kind == fm.DONE:
                self.task_log.append(json.loads(text))
            elif kind == fm.FAILED:
                self.error = text
            else:
                self.tail = (self.tail + [line])[-20:]
        for f in list(self._waiting):
            if is_complete(frame_path(self.out_dir, f, self.options.format), self.report.digests.get(f)):
                self._waiting.remove(f)
                self.progress(f"frame {f} done ({self.n_done}/{self.n_todo}) on the cluster")
        return self.proc is not None and (self.proc.poll() is None or not self._lines.empty())

    def wait(self, interval: float = 0.5) -> None:
        """Block until the client ends (background mode, scripts)."""
        while self.poll():
            time.sleep(interval)
        self.poll()

    def stop(self) -> None:
        """End the client and its cluster (a local one stops with it)."""
        import signal
        import subprocess

        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(20)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()

    def finish(self) -> FilmReport:
        """After the client ended: the shot's report, its contact sheet and movie made here.
        Raises :class:`FilmError` when the client failed or frames are missing."""
        if self.proc is not None:
            self.wait(0.1)
            if self.proc.returncode != 0:
                reason = self.error or " ".join(" | ".join(self.tail[-5:]).split())[:600]
                raise FilmError(f"the cluster film failed (client exit {self.proc.returncode}): {reason}")
        report = self.report
        report.rendered = sorted(f for task in self.task_log for f in task.get("rendered", []))
        report.skipped = [f for f in report.frames if f not in set(report.rendered)]
        missing = report.missing
        if missing:
            raise FilmError(f"frames {missing[:10]} missing after the cluster run")
        report.contact_sheet, report.movie = finish_shot(self.path, self.options, self.out_dir,
                                                         bool(report.rendered), self.progress, report)
        write_json(self.out_dir / JOB_FOLDER / "tasks.json", {"scheduler": self.scheduler,
                                                              "tasks": self.task_log})
        return report
