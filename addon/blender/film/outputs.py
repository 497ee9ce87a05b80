"""Outputs besides the frames: EXR camera headers, the contact sheet (saved through Blender's
image API), the MP4 (Blender's FFMPEG) and small JSON records."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

import bpy

from ...formats.atomic import atomic_path, write_text
from ...formats.images import png_is_whole
from . import frames
from .options import FilmError
from .render_settings import _fps_pair

# --------------------------------------------------------------------------- camera matrices

def exr_camera_matrices(scene, cam_obj) -> tuple[np.ndarray, np.ndarray]:
    """``worldToCamera`` and ``worldToNDC`` in OpenEXR's conventions, as Imath M44f (float32).

    OpenEXR (ImfStandardAttributes.h): camera space is left-handed, +x right, +y up, +z the
    viewing direction (RenderMan's); NDC has (0, 0) at the top-left and (1, 1) at the
    bottom-right of the display window. Imath multiplies row vectors (``p' = p M``), so the
    column-vector matrices below are stored transposed.

    Blender world = common frame - ``scanreel_offset`` (also written to the header).
    """
    world_to_blender_cam = np.linalg.inv(np.array(cam_obj.matrix_world))
    flip_z = np.diag([1.0, 1.0, -1.0, 1.0])        # Blender cameras look down -Z
    world_to_camera = flip_z @ world_to_blender_cam
    depsgraph = bpy.context.evaluated_depsgraph_get()
    r = scene.render
    proj = np.array(cam_obj.calc_matrix_camera(depsgraph, x=r.resolution_x, y=r.resolution_y,
                                               scale_x=r.pixel_aspect_x, scale_y=r.pixel_aspect_y))
    # OpenGL clip space (x, y in [-1, 1], y up) -> OpenEXR NDC (x, y in [0, 1], y down).
    to_ndc = np.array([[0.5, 0, 0, 0.5], [0, -0.5, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]])
    world_to_ndc = to_ndc @ proj @ world_to_blender_cam
    # ascontiguousarray: the OpenEXR binding reads the raw buffer and ignores strides.
    return (np.ascontiguousarray(world_to_camera.T, dtype=np.float32),
            np.ascontiguousarray(world_to_ndc.T, dtype=np.float32))


def write_exr_header(src: Path, dst: Path, attributes: dict) -> None:
    """Copy an EXR (single- or multi-part) to ``dst`` with extra header attributes on every part."""
    import OpenEXR
    with OpenEXR.File(str(src), separate_channels=True) as f:
        for part in f.parts:
            part.header.update(attributes)
        f.write(str(dst))


# --------------------------------------------------------------------------- contact sheet

def save_png(rgb: np.ndarray, out_path: Path) -> Path:
    """Write (h, w, 3) display-referred float pixels in [0, 1] (top row first) as an 8-bit PNG
    through Blender's image API, atomically (:mod:`addon.formats.atomic`).

    The image is a byte (non-float) image, so Blender stores the values as they are and the
    file holds the same display values; the datablock is removed again afterwards.
    """
    rgb = np.clip(np.asarray(rgb, np.float32), 0.0, 1.0)
    h, w, _ = rgb.shape
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1]                 # Blender's pixel rows run bottom to top
    out_path = Path(out_path)
    img = bpy.data.images.new(f".ScanReel {out_path.name}", w, h, alpha=False, float_buffer=False)
    try:
        img.pixels.foreach_set(rgba.ravel())
        with atomic_path(out_path) as tmp:
            img.filepath_raw = tmp
            img.file_format = 'PNG'
            img.save()
            # Blender reports a save on a full disk as done: check before the rename
            if not png_is_whole(tmp):
                raise frames.FrameWriteError(f"{out_path}: Blender wrote an incomplete file "
                                             f"(a full disk?)")
    finally:
        bpy.data.images.remove(img)
    return out_path


def load_frame_pixels(path: Path) -> np.ndarray:
    """(h, w, 3) float32 display pixels of a PNG or EXR frame, top row first."""
    path = Path(path)
    if path.suffix == ".exr":
        import OpenEXR
        with OpenEXR.File(str(path)) as f:
            part = f.parts[0]
            ch = part.channels
            name = next(k for k in ch if k.endswith("Combined") or k.endswith("RGBA") or k.endswith("RGB"))
            px = np.asarray(ch[name].pixels, np.float32)[..., :3]
        lin = np.clip(px, 0, None)
        return np.clip((lin / (1 + lin)) ** (1 / 2.2) * 1.6, 0, 1)   # quick-look tone map
    return image_pixels(path)[:, :, :3]


def image_pixels(path: Path) -> np.ndarray:
    """(h, w, 4) float32 RGBA pixels of an image file read through Blender, top row first
    (the image is removed from ``bpy.data`` again)."""
    img = bpy.data.images.load(str(path))
    try:
        w, h = img.size
        buf = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(buf)
    finally:
        bpy.data.images.remove(img)
    return buf.reshape(h, w, 4)[::-1]


def contact_sheet(paths, out_path: Path, columns: int = 6, thumb_width: int = 160) -> Path | None:
    """One PNG of frame thumbnails in reading order (every frame when few, else evenly picked)."""
    paths = [Path(p) for p in paths if frames.is_complete(Path(p))]
    if not paths:
        return None
    if len(paths) > 4 * columns:
        paths = [paths[i] for i in np.linspace(0, len(paths) - 1, 4 * columns).round().astype(int)]
    thumbs = []
    for p in paths:
        px = load_frame_pixels(p)
        h, w, _ = px.shape
        step = max(1, int(math.ceil(w / thumb_width)))
        hh, ww = h // step * step, w // step * step
        small = px[:hh, :ww].reshape(hh // step, step, ww // step, step, 3).mean((1, 3))
        thumbs.append(small)
    th, tw = thumbs[0].shape[:2]
    cols = min(columns, len(thumbs))
    rows = int(math.ceil(len(thumbs) / cols))
    gap = 4
    sheet = np.full((rows * (th + gap) + gap, cols * (tw + gap) + gap, 3), 0.12, np.float32)
    for i, t in enumerate(thumbs):
        r, c = divmod(i, cols)
        y, x = gap + r * (th + gap), gap + c * (tw + gap)
        sheet[y:y + t.shape[0], x:x + t.shape[1]] = t[:th, :tw]
    return save_png(sheet, out_path)


# --------------------------------------------------------------------------- movie

def encode_mp4(frame_paths, out_path: Path, fps: float = 24.0) -> Path:
    """Assemble PNG frames into an H.264 MP4 with Blender's FFMPEG (through a temporary
    sequencer scene, removed afterwards). Frames may come from several folders (the shots of a
    film): each run of frames from one folder becomes one image strip, played one after another."""
    frame_paths = [Path(p) for p in frame_paths]
    if not frame_paths:
        raise FilmError("no frames to encode")
    first = bpy.data.images.load(str(frame_paths[0]))
    w, h = first.size
    bpy.data.images.remove(first)
    out_path = Path(out_path)
    tmp_dir = out_path.parent / f".mp4-{os.getpid()}"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    window_scene = bpy.context.window.scene if bpy.context.window else None
    sc = bpy.data.scenes.new("ScanReel MP4")
    try:
        se = sc.sequence_editor_create()
        strips = se.strips if hasattr(se, "strips") else se.sequences
        runs = []                       # consecutive frames that share a folder
        for p in frame_paths:
            if runs and runs[-1][0].parent == p.parent:
                runs[-1].append(p)
            else:
                runs.append([p])
        start = 1
        for k, run in enumerate(runs):
            try:
                strip = strips.new_image(f"frames{k}", str(run[0]), 1, start, fit_method='FIT')
            except TypeError:
                strip = strips.new_image(f"frames{k}", str(run[0]), 1, start)
            for p in run[1:]:
                strip.elements.append(p.name)
            strip.directory = str(run[0].parent) + os.sep
            start += len(run)
        sc.frame_start, sc.frame_end = 1, len(frame_paths)
        r = sc.render
        # H.264 (yuv420p) needs even sizes: round down and let the strip fit.
        r.resolution_x, r.resolution_y, r.resolution_percentage = w - w % 2, h - h % 2, 100
        r.fps, r.fps_base = _fps_pair(fps)
        im = r.image_settings
        if hasattr(im, "media_type"):
            im.media_type = 'VIDEO'
        im.file_format = 'FFMPEG'
        r.ffmpeg.format = 'MPEG4'
        r.ffmpeg.codec = 'H264'
        r.ffmpeg.constant_rate_factor = 'HIGH'
        r.use_file_extension = True
        r.filepath = str(tmp_dir / "film_")
        sc.view_settings.view_transform = 'Standard'   # PNGs are already display-referred
        try:
            bpy.ops.render.render(animation=True, scene=sc.name)
        except RuntimeError as exc:
            raise FilmError(f"FFMPEG could not write {out_path.name}: {str(exc).strip()}") from None
        produced = sorted(tmp_dir.glob("*.mp4"))
        if not produced:
            raise FilmError(f"FFMPEG wrote no movie into {tmp_dir}")
        os.replace(produced[0], out_path)
    finally:
        bpy.data.scenes.remove(sc)
        if window_scene is not None and bpy.context.window is not None:
            try:
                bpy.context.window.scene = window_scene
            except (ReferenceError, TypeError):
                pass
        for leftover in tmp_dir.glob("*"):
            leftover.unlink()
        tmp_dir.rmdir()
    return out_path


def write_json(path: Path, doc: dict) -> None:
    write_text(path, json.dumps(doc, indent=1))


# --------------------------------------------------------------------------- where outputs go

def extension_package() -> str | None:
    """The extension's package name (``bl_ext.<repo>.<id>``) when running installed, else None."""
    head, sep, _ = __package__.partition(".addon.")
    return head if sep and head.startswith("bl_ext.") else None


def extension_folder() -> Path:
    """The folder the add-on's code lives in (the extension folder once installed)."""
    return Path(__file__).resolve().parents[3]


def user_folder(scene, sub: str) -> Path:
    """A folder for files the add-on makes (generated camera paths, ...): next to the saved
    .blend, else the extension's user folder (``bpy.utils.extension_path_user``), else the user
    cache; never inside the extension itself. Created when missing."""
    if bpy.data.filepath:
        folder = Path(bpy.path.abspath("//" + sub))
    elif extension_package():
        folder = Path(bpy.utils.extension_path_user(extension_package(), path=sub, create=True))
    else:
        from ...formats.demo_scan import user_cache_dir
        folder = user_cache_dir() / sub
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def output_folder(setting: str) -> Path:
    """The film's output folder from the Film panel's setting.

    Raises
    ------
    FilmError
        For a path relative to the .blend (``//film``) while the file is unsaved (it would land
        in whatever folder Blender was started from), and for a folder inside the installed
        extension (an update deletes it).
    """
    if not setting:
        raise FilmError("choose an Output folder for the film")
    if setting.startswith("//") and not bpy.data.filepath:
        raise FilmError(f"Output {setting!r} is relative to the .blend file, which is not saved yet: "
                        "save the file or choose an absolute Output folder")
    folder = Path(bpy.path.abspath(setting)).resolve()
    if extension_package() and folder.is_relative_to(extension_folder()):
        raise FilmError(f"Output {folder} is inside the ScanReel extension's own folder, which an "
                        "update replaces: choose another folder")
    return folder
