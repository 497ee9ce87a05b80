"""Frames: each frame renders to a hidden temporary name in the output folder and is renamed
into place (``os.replace``), so a killed render leaves no corrupt frame. A frame is claimed with
an OS file lock (``fcntl.flock``) held while it renders: the kernel drops it when a process
dies, so several processes (or ``--frames`` chunks) can share a film on one machine without
rendering a frame twice, and a rerun redoes exactly the missing frames."""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bpy

from . import outputs
from .options import EXR_MAGIC, FRAME_EXT, PNG_MAGIC, FilmError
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


def is_complete(path: Path) -> bool:
    """A finished frame: present, non-empty and starting with its format's magic bytes."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return False
    return head.startswith(PNG_MAGIC) if path.suffix == ".png" else \
        head.startswith(EXR_MAGIC) if path.suffix == ".exr" else len(head) > 0


def _remove_partials(out_dir: Path, final: Path) -> None:
    for leftover in out_dir.glob(f".{final.stem}.part-*"):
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
        return [f for f in self.frames if not is_complete(frame_path(self.out_dir, f, self.fmt))]

    fmt: str = "png"


def _fmt_time(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s // 60 % 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def render_frames(scene, out_dir, frames, fmt: str = "png", progress=print,
                  offset=None) -> FilmReport:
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

    Frames already complete are skipped. Each frame is claimed with a :class:`FrameClaim`;
    frames another process holds are retried at the end with a blocking claim, so when this
    returns every frame of ``frames`` is finished (by this process or another).

    Raises
    ------
    FilmError
        When Blender fails to render or write a frame.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = [int(f) for f in frames]
    report = FilmReport(out_dir=out_dir, frames=frames, fmt=fmt)
    offset = scene_offset(scene) if offset is None else np.asarray(offset, np.float64)
    todo = [f for f in frames if not is_complete(frame_path(out_dir, f, fmt))]
    todo_set = set(todo)
    report.skipped.extend(f for f in frames if f not in todo_set)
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
            if is_complete(final):          # finished by another process meanwhile
                return False
            _remove_partials(out_dir, final)
            tmp = out_dir / f".{final.stem}.part-{os.getpid()}{final.suffix}"
            scene.frame_set(frame)
            scene.render.filepath = str(tmp)
            t0 = time.perf_counter()
            result = bpy.ops.render.render(write_still=True, scene=scene.name)
            t_render = time.perf_counter() - t0
            if 'FINISHED' not in result or not tmp.is_file():
                raise FilmError(f"frame {frame}: Blender did not write {tmp.name} ({result})")
            t1 = time.perf_counter()
            if fmt == "exr":
                w2c, w2ndc = outputs.exr_camera_matrices(scene, scene.camera)
                tmp2 = out_dir / f".{final.stem}.part-{os.getpid()}h{final.suffix}"
                outputs.write_exr_header(tmp, tmp2, {
                    "worldToCamera": w2c, "worldToNDC": w2ndc,
                    "scanreel_offset": offset.astype(np.float32),
                    "scanreel_frame": int(frame)})
                tmp.unlink()
                tmp = tmp2
            os.replace(tmp, final)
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
