"""Frames: each frame renders to a hidden temporary name in the output folder and is renamed
into place (``os.replace``), so a killed render leaves no corrupt frame. A frame is claimed with
an OS file lock (``fcntl.flock``) held while it renders: the kernel drops it when a process
dies, so several processes (or ``--frames`` chunks) can share a film on one machine without
rendering a frame twice, and a rerun redoes exactly the missing frames.

A frame is *finished* only when its sidecar ``frame_NNNN.png.done`` (JSON) names the digest of
the settings it was asked for and the SHA-256 and size of the file under the final name. The
order of writing makes every interruption safe: the temporary file is checked to decode
completely (:mod:`addon.formats.images`; a full disk left truncated and 0-byte frames that
Blender reported as saved), then the sidecar is written atomically, then the frame is renamed
into place. A kill at any point leaves a frame that does not match its sidecar, which the next
run renders again. A frame finished with other settings (a rerun at another size or quality) is
never mixed in nor overwritten: it is moved to ``superseded/<its digest>/`` before its
replacement renders. A frame that cannot be written stops the run with :class:`FrameWriteError`
(``render/movie.py`` exits 4); everything finished before stays."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bpy

from ...formats.atomic import atomic_open
from ...formats.images import image_is_whole
from . import outputs
from .options import FRAME_EXT, FilmError
from .scene import scene_offset

# --------------------------------------------------------------------------- frame claims

class FrameClaim:
    """An exclusive OS lock on ``<frame>.lock`` while one process renders that frame.

    ``fcntl.flock`` locks die with their process, so a killed render never blocks a rerun and
    nothing has to guess whether a claim is stale. (On network file systems without flock
    support, give each machine its own ``--frames`` chunk.)
    """

    def __init__(self, lock_path: Path, blocking: bool = False):
        self.lock_path = lock_path
        self.blocking = blocking
        self.fd = None

    def __enter__(self):
        self.fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _lock(self.fd, self.blocking)
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            return False
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{socket.gethostname()} {os.getpid()} {time.time():.0f}\n".encode())
        return True

    def __exit__(self, *exc):
        if self.fd is not None:
            try:
                # Unlink before unlocking: a waiter that then gets the lock on the old inode
                # re-checks the (already final) frame and skips it.
                os.unlink(self.lock_path)
            except FileNotFoundError:
                pass
            os.close(self.fd)
            self.fd = None
        return False


def _lock(fd, blocking):
    try:
        import fcntl
    except ImportError:                       # Windows
        import msvcrt
        mode = msvcrt.LK_LOCK if blocking else msvcrt.LK_NBLCK
        try:
            msvcrt.locking(fd, mode, 1)
        except OSError:
            raise BlockingIOError from None
        return
    fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))


def frame_path(out_dir: Path, frame: int, fmt: str) -> Path:
    return Path(out_dir) / f"frame_{frame:04d}{FRAME_EXT[fmt]}"


class FrameWriteError(FilmError):
    """A frame could not be written (full disk, I/O error). Frames finished before are kept."""


SIDECAR_SUFFIX = ".done"
SUPERSEDED_DIR = "superseded"

# (path, inode, size, mtime_ns) -> SHA-256 already computed in this process
_HASHED: dict = {}


def sidecar_path(path: Path) -> Path:
    """``frame_NNNN.png`` -> ``frame_NNNN.png.done``."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _sha256(path: Path, st=None) -> str:
    st = st or os.stat(path)
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _HASHED:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _HASHED[key] = h.hexdigest()
    return _HASHED[key]


def read_sidecar(path: Path) -> dict | None:
    """The sidecar of frame ``path`` as a dict, or None when missing or unreadable."""
    try:
        record = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def is_complete(path: Path, digest: str | None = None) -> bool:
    """A finished frame: its sidecar names this file's size and SHA-256 and, when ``digest`` is
    given, these settings. (The file was checked to decode completely before the sidecar was
    written; the hash pins it to those bytes.)"""
    path = Path(path)
    record = read_sidecar(path)
    if record is None or (digest is not None and record.get("settings") != digest):
        return False
    try:
        st = os.stat(path)
        return st.st_size == record.get("bytes") and _sha256(path, st) == record.get("sha256")
    except OSError:
        return False


def _digest(value) -> str:
    text = json.dumps(value, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def scene_signature(scene, extra: dict | None = None) -> str:
    """Digest of what decides a frame's pixels apart from the camera's animation: render
    settings, colour management, output format, lights, world, the visible objects (vertex
    counts, own transforms and parents, materials, modifiers) and ``extra`` (the film's options)."""
    r = scene.render
    engine = r.engine
    samples = None
    if engine == "CYCLES":
        samples = [scene.cycles.samples, getattr(scene.cycles, "use_denoising", None),
                   getattr(scene.cycles, "max_bounces", None), getattr(scene.cycles, "seed", None)]
    elif hasattr(scene, "eevee"):
        samples = getattr(scene.eevee, "taa_render_samples", None)
    vs, im = scene.view_settings, r.image_settings
    objects = []
    for obj in sorted(scene.objects, key=lambda o: o.name):
        if obj.hide_render or obj.type == "CAMERA":
            continue
        data = obj.data
        # matrix_basis and the parent, not matrix_world (the depsgraph's last evaluation: see
        # _camera_state); the parents are in this list with their own.
        item = [obj.name, obj.type, [round(v, 9) for row in obj.matrix_basis for v in row],
                obj.parent.name if obj.parent else None,
                [round(v, 9) for row in obj.matrix_parent_inverse for v in row] if obj.parent else None,
                [m.name for m in obj.modifiers], [s.material.name if s.material else "" for s in
                                                  obj.material_slots]]
        if obj.type == "MESH":
            item.append(len(data.vertices))
            item.append(len(data.polygons))
        elif obj.type == "LIGHT":
            item.append([data.type, round(data.energy, 9), list(data.color)])
        objects.append(item)
    cam = scene.camera.data if scene.camera is not None else None
    return _digest({
        "engine": engine, "samples": samples,
        "resolution": [r.resolution_x, r.resolution_y, r.resolution_percentage],
        "film_transparent": r.film_transparent,
        "view": [vs.view_transform, vs.look, round(vs.exposure, 9), round(vs.gamma, 9)],
        "image": [im.file_format, im.color_depth, im.color_mode, getattr(im, "exr_codec", None)],
        "world": scene.world.name if scene.world else None,
        "camera": None if cam is None else [cam.type, round(cam.sensor_width, 9),
                                            round(cam.clip_start, 9), round(cam.clip_end, 9),
                                            cam.dof.use_dof, cam.sensor_fit],
        "objects": objects, "extra": extra or {}})


#: The camera's own transform properties that enter a frame's digest where they are not animated.
_CAMERA_PROPS = ("location", "rotation_mode", "rotation_quaternion", "rotation_euler",
                 "rotation_axis_angle", "scale")


def _static_values(owner, names, animated) -> list:
    """``[name, values...]`` per property, ``None`` for each channel an F-curve drives (its
    value is only the last evaluated frame's)."""
    out = []
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, str):
            out.append([name, value])
            continue
        values = list(value) if hasattr(value, "__len__") else [value]
        out.append([name] + [None if (name, i) in animated else round(float(v), 9)
                             for i, v in enumerate(values)])
    return out


def _camera_state(scene, frame: int):
    """The camera's animated values at ``frame`` (F-curves evaluated, no scene update).

    The rest is the camera's own un-animated properties and its parent, not ``matrix_world``
    (the depsgraph's last evaluation) nor an animated property's value (the last frame set):
    both depend on which frame the process rendered last, so a cluster worker that keeps its
    scene between tasks, or a UI session, would disagree with a fresh process on every digest.
    """
    from ..camera_bridge import iter_fcurves

    cam_obj = scene.camera
    if cam_obj is None:
        return None
    state = []
    for owner, names in ((cam_obj, _CAMERA_PROPS), (cam_obj.data, ("lens",))):
        curves = sorted(iter_fcurves(owner), key=lambda c: (c.data_path, c.array_index))
        animated = {(fc.data_path, fc.array_index) for fc in curves}
        state.append(_static_values(owner, names, animated))
        for fc in curves:
            state.append([fc.data_path, fc.array_index, round(float(fc.evaluate(frame)), 7)])
    state.append(cam_obj.parent.name if cam_obj.parent else None)
    return state


def frame_digest(scene, frame: int, signature: str) -> str:
    """The settings digest a finished ``frame`` must carry: ``signature`` and the camera there."""
    return _digest([signature, int(frame), _camera_state(scene, frame)])


def _supersede(out_dir: Path, final: Path, progress) -> None:
    """Move a frame that is not the one asked for out of the way, keeping it when it is whole.

    Frames of other settings go to ``superseded/<their digest>/``, whole frames without a
    sidecar (an older ScanReel, another tool) to ``superseded/unverified/``; a file that does
    not decode (a partial frame) is removed. Its sidecar goes with it.
    """
    side = sidecar_path(final)
    if not final.exists():
        side.unlink(missing_ok=True)
        return
    record = read_sidecar(final)
    if record is not None and is_complete(final):
        # grouped by the run's settings (the digest without the camera), one folder per run
        where = out_dir / SUPERSEDED_DIR / str(record.get("signature") or record.get("settings"))[:16]
    elif image_is_whole(final):
        where = out_dir / SUPERSEDED_DIR / "unverified"
    else:
        final.unlink(missing_ok=True)
        side.unlink(missing_ok=True)
        progress(f"{final.name}: removed an incomplete file left by an earlier run")
        return
    where.mkdir(parents=True, exist_ok=True)
    os.replace(final, where / final.name)
    if side.exists():
        os.replace(side, where / side.name)
    progress(f"{final.name}: rendered with other settings, kept in {where.relative_to(out_dir)}/")


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_failure(frame: int, out_dir: Path, what: str, exc: BaseException | None = None) -> FrameWriteError:
    try:
        free = shutil.disk_usage(out_dir).free
        space = f"; {free / 2 ** 20:.1f} MB free on that disk"
    except OSError:
        space = ""
    reason = f" ({exc.strerror or exc})" if isinstance(exc, OSError) else ""
    full = isinstance(exc, OSError) and exc.errno == errno.ENOSPC
    return FrameWriteError(f"frame {frame}: {what}{reason}{space}"
                           + ("; the disk is full" if full else "")
                           + "; frames finished before are kept, rerun to continue")


def finish_frame(out_dir: Path, frame: int, tmp: Path, final: Path, digest: str,
                 signature: str = "") -> None:
    """Check ``tmp`` decodes completely, write the sidecar, then rename ``tmp`` to ``final``.

    Raises FrameWriteError (``tmp`` removed) when the file is incomplete or a write fails.
    """
    try:
        if not image_is_whole(tmp):
            size = tmp.stat().st_size if tmp.exists() else 0
            raise _write_failure(frame, out_dir, f"Blender reported the frame saved but wrote an "
                                 f"incomplete file ({size} bytes)")
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        st = os.stat(tmp)
        record = {"frame": int(frame), "settings": digest, "signature": signature, "bytes": st.st_size,
                  "sha256": _sha256(tmp, st), "host": socket.gethostname(), "pid": os.getpid(),
                  "time": round(time.time(), 3)}
        with atomic_open(sidecar_path(final), "w", encoding="utf-8") as f:
            json.dump(record, f)
        os.replace(tmp, final)
        _fsync_dir(out_dir)
    except FrameWriteError:
        tmp.unlink(missing_ok=True)
        raise
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _write_failure(frame, out_dir, "could not be written", exc) from None


def _remove_partials(out_dir: Path, final: Path) -> None:
    side = sidecar_path(final)
    leftovers = list(out_dir.glob(f".{final.stem}.part-*")) + list(out_dir.glob(f".{side.stem}.part-*"))
    for leftover in leftovers:
        try:
            leftover.unlink()
        except FileNotFoundError:
            pass


# --------------------------------------------------------------------------- frame loop

@dataclass
class FilmReport:
    """Result of :func:`render_frames`."""

    out_dir: Path
    frames: list = field(default_factory=list)        # every frame of the range
    rendered: list = field(default_factory=list)
    skipped: list = field(default_factory=list)       # finished before (or by another process)
    seconds: dict = field(default_factory=dict)       # frame -> render seconds
    io_seconds: float = 0.0                           # renames, EXR headers
    total_seconds: float = 0.0
    contact_sheet: Path | None = None
    movie: Path | None = None

    @property
    def missing(self) -> list:
        return [f for f in self.frames if not is_complete(frame_path(self.out_dir, f, self.fmt),
                                                          self.digests.get(f))]

    fmt: str = "png"
    digests: dict = field(default_factory=dict)        # frame -> settings digest asked for
    signature: str = ""                                # scene_signature of the run

    def digest(self, scene, frame: int) -> str:
        """The digest ``frame`` must carry (also for frames outside this run's chunk)."""
        if frame not in self.digests:
            self.digests[frame] = frame_digest(scene, frame, self.signature)
        return self.digests[frame]


def _fmt_time(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s // 60 % 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def render_frames(scene, out_dir, frames, fmt: str = "png", progress=print,
                  offset=None, settings: dict | None = None) -> FilmReport:
    """Render ``frames`` of the scene's camera into ``out_dir``, resumable and shareable.

    Parameters
    ----------
    scene : bpy.types.Scene
        Already set up (:func:`build_film_scene`).
    out_dir : Path
        Frames become ``frame_NNNN.png`` / ``.exr`` there.
    frames : iterable of int
    fmt : "png", "exr" or "mp4" (mp4 renders PNG frames; see :func:`encode_mp4`)
    progress : callable(str)
        Gets one line per frame (time and ETA) and the summary.
    settings : dict, optional
        What else decides the pixels (the film's options), folded into every frame's digest
        with :func:`scene_signature` and the camera at that frame.

    Frames already complete are skipped. Each frame is claimed with a :class:`FrameClaim`;
    frames another process holds are retried at the end with a blocking claim, so when this
    returns every frame of ``frames`` is finished (by this process or another).

    Raises
    ------
    FrameWriteError
        When a frame cannot be written (full disk, I/O error): the run stops there, with
        every frame finished before kept.
    FilmError
        When Blender fails to render a frame.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FrameWriteError(f"{out_dir}: cannot create the output folder ({exc.strerror or exc})") from None
    frames = [int(f) for f in frames]
    signature = scene_signature(scene, settings)
    digests = {f: frame_digest(scene, f, signature) for f in frames}
    report = FilmReport(out_dir=out_dir, frames=frames, fmt=fmt, digests=digests, signature=signature)
    offset = scene_offset(scene) if offset is None else np.asarray(offset, np.float64)
    todo = [f for f in frames if not is_complete(frame_path(out_dir, f, fmt), digests[f])]
    todo_set = set(todo)
    report.skipped.extend(f for f in frames if f not in todo_set)
    for f in report.skipped:
        # A render killed between finishing a frame and dropping its claim leaves the claim's
        # file behind. Nobody holds its lock (the kernel dropped it with the process), so
        # taking the claim here and letting it go removes the file; a live holder keeps it.
        lock = out_dir / f".{frame_path(out_dir, f, fmt).name}.lock"
        if lock.exists():
            with FrameClaim(lock, blocking=False):
                pass
    if report.skipped:
        progress(f"{len(report.skipped)} of {len(frames)} frames already done, skipping them")
    n_todo = len(todo)
    n_skipped_before = len(report.skipped)
    deferred = []

    def one(frame, blocking):
        final = frame_path(out_dir, frame, fmt)
        with FrameClaim(out_dir / f".{final.name}.lock", blocking) as got:
            if not got:
                return None
            if is_complete(final, digests[frame]):   # finished by another process meanwhile
                return False
            _remove_partials(out_dir, final)
            _supersede(out_dir, final, progress)
            tmp = out_dir / f".{final.stem}.part-{os.getpid()}{final.suffix}"
            scene.frame_set(frame)
            scene.render.filepath = str(tmp)
            t0 = time.perf_counter()
            result = bpy.ops.render.render(write_still=True, scene=scene.name)
            t_render = time.perf_counter() - t0
            if 'FINISHED' not in result:
                tmp.unlink(missing_ok=True)
                raise FilmError(f"frame {frame}: Blender did not render it ({result})")
            if not tmp.is_file():
                raise _write_failure(frame, out_dir, f"Blender wrote no file {tmp.name}")
            t1 = time.perf_counter()
            if fmt == "exr":
                w2c, w2ndc = outputs.exr_camera_matrices(scene, scene.camera)
                tmp2 = out_dir / f".{final.stem}.part-{os.getpid()}h{final.suffix}"
                try:
                    outputs.write_exr_header(tmp, tmp2, {
                        "worldToCamera": w2c, "worldToNDC": w2ndc,
                        "scanreel_offset": offset.astype(np.float32),
                        "scanreel_frame": int(frame)})
                except Exception as exc:
                    tmp2.unlink(missing_ok=True)
                    raise _write_failure(frame, out_dir, "could not write its EXR header", exc) from None
                finally:
                    tmp.unlink(missing_ok=True)
                tmp = tmp2
            finish_frame(out_dir, frame, tmp, final, digests[frame], signature)
            report.io_seconds += time.perf_counter() - t1
            report.seconds[frame] = t_render
            return True

    done_here = 0
    for frame in todo:
        status = one(frame, blocking=False)
        if status is None:
            deferred.append(frame)
            continue
        if status is False:
            report.skipped.append(frame)
            continue
        report.rendered.append(frame)
        done_here += 1
        mean = sum(report.seconds.values()) / len(report.seconds)
        handled = done_here + len(deferred) + len(report.skipped) - n_skipped_before
        progress(f"frame {frame} ({done_here}/{n_todo}) {report.seconds[frame]:.2f} s, "
                 f"ETA {_fmt_time(mean * max(n_todo - handled, 0))}")
    for frame in deferred:
        # Another process held it; wait for its lock, then render only if it is still missing.
        status = one(frame, blocking=True)
        if status:
            report.rendered.append(frame)
            progress(f"frame {frame} {report.seconds[frame]:.2f} s (retried after another process)")
        else:
            report.skipped.append(frame)
    report.total_seconds = time.perf_counter() - t_start
    return report
