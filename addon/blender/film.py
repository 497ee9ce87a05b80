"""Film scenes: materials, lights, world, camera keys, render settings and the frame loop.

Shared by the Film panel (:mod:`.ops_film`) and the headless entry point ``render/movie.py``.
Everything here works on a plain :class:`FilmOptions` and the current scene; nothing reads UI
state. The pieces:

* **Materials** (Principled BSDF) read the scan's ``Col`` attribute as base colour and its
  ``intensity`` as roughness (a strong laser return means a smooth, bright surface); a scan
  with intensity but no colour gets a grey ramp of it as base colour.
* **Points** render as real Cycles point clouds through a Geometry Nodes "Mesh to Points"
  modifier (no apply step, works on 4.2 and 5.x) whose radius comes from the measured point
  spacing. **Meshes** are smooth-shaded.
* **Light**: an HDR/EXR environment map when given, else a procedural Hosek-Wilkie sky (both
  versions have it) plus a matching sun, plus rectangle area lights under the top of the scene
  (laser scans are often interiors that the sky cannot reach). AgX view transform and exposure.
* **Camera**: keys from :mod:`addon.core.camera_path` samples, written in bulk
  (:mod:`.camera_bridge`); depth of field when the path sets an f-stop.
* **Frames** (:func:`render_frames`): each frame renders to a hidden temporary name in the
  output folder and is renamed into place (``os.replace``), so a killed render leaves no corrupt
  frame. A frame is claimed with an OS file lock (``fcntl.flock``) held while it renders: the
  kernel drops it when a process dies, so several processes (or ``--frames`` chunks) can share a
  film on one machine without rendering a frame twice, and a rerun redoes exactly the missing
  frames. EXR frames get ``worldToCamera`` / ``worldToNDC`` header matrices (OpenEXR
  conventions, see :func:`exr_camera_matrices`).
* **Outputs**: PNG, multilayer EXR (beauty, depth, normal), MP4 assembled by Blender's FFMPEG
  from the finished PNG frames, and a contact sheet PNG.
"""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import bpy

from ..core import camera_path as cpath
from . import camera_bridge
from .mesh_bridge import COLOR_ATTRIBUTE, DataTransaction
from .scan_objects import add_points_display

REPO_ROOT = Path(__file__).resolve().parents[2]
CAMERA_PATHS_DIR = REPO_ROOT / "camera_paths"
ENGINES = ("CYCLES", "EEVEE", "WORKBENCH")
FORMATS = ("png", "exr", "mp4")
MODES = ("points", "mesh", "both")
FRAME_EXT = {"png": ".png", "exr": ".exr", "mp4": ".png"}
QUALITY = {
    # resolution, samples, denoise, max light bounces, frame step
    "preview": ((320, 180), 8, False, 3, 4),
    "film": ((1280, 720), 64, False, 6, 1),
    "final": ((1920, 1080), 128, True, 8, 1),
}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EXR_MAGIC = b"\x76\x2f\x31\x01"


class FilmError(ValueError):
    """A film could not be set up or rendered (bad input, missing file, failed frame)."""


@dataclass
class FilmOptions:
    """Everything a film render needs, as plain values (the Film panel and movie.py fill it)."""

    engine: str = "CYCLES"
    samples: int = 64
    resolution: tuple[int, int] = (1280, 720)
    denoise: bool = False
    output: Path = Path("out/film")
    format: str = "png"
    mode: str = "both"
    frames: tuple[int, int] | None = None      # inclusive; None: the path's range
    exposure: float = 0.0
    environment: Path | None = None            # HDR/EXR; None: procedural sky
    environment_strength: float = 1.0
    sun_strength: float = 3.0
    sun_elevation: float = 35.0                # degrees
    sun_azimuth: float = 140.0                 # degrees, from +X towards +Y
    area_lights: bool = True
    area_power: float = 40.0                   # W per m^2 of light
    point_radius: float | None = None          # m; None: from the point spacing
    point_radius_scale: float = 0.6            # radius = scale * median spacing
    seed: int = 0
    max_bounces: int = 6                       # Cycles; interiors bounce a lot, so keep it low
    frame_step: int = 1                        # render every n-th frame (previews)
    contact_sheet: bool = True
    skip_existing: bool = True

    def validate(self) -> None:
        if self.engine not in ENGINES:
            raise FilmError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.format not in FORMATS:
            raise FilmError(f"format must be one of {', '.join(FORMATS)}, got {self.format!r}")
        if self.mode not in MODES:
            raise FilmError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        w, h = self.resolution
        if not (4 <= w <= 16384 and 4 <= h <= 16384):
            raise FilmError(f"resolution {w}x{h} out of range (4..16384)")
        if not 1 <= self.samples <= 65536:
            raise FilmError(f"samples must be 1..65536, got {self.samples}")
        if self.frames is not None and self.frames[1] < self.frames[0]:
            raise FilmError(f"empty frame range {self.frames[0]}-{self.frames[1]}")
        if self.frame_step < 1 or self.max_bounces < 0:
            raise FilmError("frame step must be >= 1 and bounces >= 0")
        if self.environment is not None and not Path(self.environment).is_file():
            raise FilmError(f"{self.environment}: environment map not found")


# --------------------------------------------------------------------------- scene inspection

def is_point_object(obj) -> bool:
    """A vertex-only mesh (what the importer makes) or a PointCloud."""
    return obj.type == 'POINTCLOUD' or (obj.type == 'MESH' and len(obj.data.polygons) == 0
                                        and len(obj.data.vertices) > 0)


def film_objects(scene) -> tuple[list, list]:
    """(point objects, mesh objects) of the scene."""
    points, meshes = [], []
    for obj in scene.objects:
        if is_point_object(obj):
            points.append(obj)
        elif obj.type == 'MESH' and len(obj.data.polygons):
            meshes.append(obj)
    return points, meshes


def scene_offset(scene) -> np.ndarray:
    """The common-frame offset of the scene's scan objects (zeros if none has one)."""
    for obj in scene.objects:
        off = obj.get("scanreel_offset")
        if off is not None:
            return np.asarray(list(off), np.float64)
    off = scene.get("scanreel_offset")
    return np.zeros(3) if off is None else np.asarray(list(off), np.float64)


def scene_bounds(objects) -> tuple[np.ndarray, np.ndarray]:
    """World-space bounding box (lo, hi) of objects, from their bound boxes (no vertex read)."""
    corners = []
    for obj in objects:
        mw = np.array(obj.matrix_world)
        bb = np.array([list(c) for c in obj.bound_box])
        corners.append(bb @ mw[:3, :3].T + mw[:3, 3])
    if not corners:
        return np.zeros(3), np.ones(3)
    allc = np.concatenate(corners)
    return allc.min(0), allc.max(0)


def estimate_point_spacing(positions: np.ndarray, n_sample: int = 400, seed: int = 0) -> float:
    """Median nearest-neighbour distance of a scan's points, without a k-d tree.

    A uniform cell hash sized for about 8 points per occupied cell (the size comes from the
    occupancy of a sub-sample: scans are surfaces, so points per cell grow with its area) is
    built over the points (one argsort of the cell keys), and each of ``n_sample`` random
    query points looks for its nearest neighbour in its 27 surrounding cells. Exact for every
    query whose neighbour lies within one cell, which the cell size makes the rule.

    Parameters
    ----------
    positions : (n, 3) float
    n_sample : int
        Number of query points.
    seed : int

    Returns
    -------
    float, metres (0 for fewer than 2 distinct points).
    """
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    n = len(positions)
    if n < 2:
        return 0.0
    lo = positions.min(0)
    extent = float((positions.max(0) - lo).max())
    if extent == 0:
        return 0.0
    rng = np.random.default_rng(seed)
    sub = positions[rng.choice(n, min(n, 200_000), replace=False)] if n > 200_000 else positions
    cell = extent / 64
    for _ in range(4):
        occupied = len(np.unique(np.floor((sub - lo) / cell).astype(np.int64) @ np.array([1 << 42, 1 << 21, 1])))
        cell = max(cell * math.sqrt(8.0 * occupied / n), extent * 1e-6)   # keys fit in int64
    dims = np.floor(extent / cell).astype(np.int64) + 3
    def keys_of(cells):
        return ((cells[..., 0] + 1) * dims + cells[..., 1] + 1) * dims + cells[..., 2] + 1
    cells_all = np.floor((positions - lo) / cell).astype(np.int64)
    keys_all = keys_of(cells_all)
    m = min(n, n_sample)
    pick = rng.choice(n, m, replace=False)
    around = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(27, 3)
    wanted = keys_of(cells_all[pick][:, None, :] + around[None])          # (m, 27)
    order = np.argsort(keys_all)
    sorted_keys = keys_all[order]
    starts = np.searchsorted(sorted_keys, wanted, "left")
    stops = np.searchsorted(sorted_keys, wanted, "right")
    nearest = np.full(m, np.nan)
    for i in range(m):
        idx = order[np.concatenate([np.arange(a, b) for a, b in zip(starts[i], stops[i]) if b > a])]
        d = np.sqrt(((positions[idx] - positions[pick[i]]) ** 2).sum(1))
        d = d[d > 0]                          # itself (and exact duplicates)
        if len(d):
            nearest[i] = d.min()
    nearest = nearest[np.isfinite(nearest)]
    return float(np.median(nearest)) if len(nearest) else 0.0


# --------------------------------------------------------------------------- materials

def _new_tree(idblock):
    if bpy.app.version < (5, 0, 0):
        idblock.use_nodes = True      # 5.0 warns on any use_nodes access; it always has nodes
    return idblock.node_tree


def scan_material(has_color: bool, has_intensity: bool, tx: DataTransaction | None = None):
    """The Principled BSDF material for scan data, one per (colour, intensity) combination.

    Reused when it already exists in the file, so re-running a setup adds nothing.
    """
    name = "ScanReel Scan" + (" Col" if has_color else "") + (" Intensity" if has_intensity else "")
    mat = bpy.data.materials.get(name)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(name)
    if tx is not None:
        tx.add(mat)
    nt = _new_tree(mat)
    nodes, links = nt.nodes, nt.links
    bsdf = next((n for n in nodes if n.type == 'BSDF_PRINCIPLED'), None) or nodes.new("ShaderNodeBsdfPrincipled")
    out = next((n for n in nodes if n.type == 'OUTPUT_MATERIAL'), None) or nodes.new("ShaderNodeOutputMaterial")
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    bsdf.inputs["Roughness"].default_value = 0.8
    bsdf.inputs["Base Color"].default_value = (0.6, 0.6, 0.6, 1.0)
    if has_color:
        col = nodes.new("ShaderNodeAttribute")
        col.attribute_type = 'GEOMETRY'
        col.attribute_name = COLOR_ATTRIBUTE
        col.location = (-500, 200)
        links.new(col.outputs["Color"], bsdf.inputs["Base Color"])
    if has_intensity:
        inten = nodes.new("ShaderNodeAttribute")
        inten.attribute_type = 'GEOMETRY'
        inten.attribute_name = "intensity"
        inten.location = (-700, -100)
        # Strong returns come from smooth or retro-reflective surfaces: rougher when weak.
        rough = nodes.new("ShaderNodeMapRange")
        rough.inputs["To Min"].default_value = 0.9
        rough.inputs["To Max"].default_value = 0.35
        rough.location = (-450, -150)
        links.new(inten.outputs["Fac"], rough.inputs["Value"])
        links.new(rough.outputs["Result"], bsdf.inputs["Roughness"])
        if not has_color:
            ramp = nodes.new("ShaderNodeValToRGB")
            ramp.color_ramp.elements[0].color = (0.02, 0.02, 0.02, 1.0)
            ramp.color_ramp.elements[1].color = (0.8, 0.8, 0.8, 1.0)
            ramp.location = (-450, 250)
            links.new(inten.outputs["Fac"], ramp.inputs["Fac"])
            links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _has_attribute(obj, name):
    data = obj.data
    return data is not None and hasattr(data, "attributes") and name in data.attributes


def setup_points(obj, radius: float, tx: DataTransaction | None = None) -> None:
    """Render a vertex-only scan object as a Cycles point cloud of ``radius`` metres."""
    mat = scan_material(_has_attribute(obj, COLOR_ATTRIBUTE), _has_attribute(obj, "intensity"), tx)
    if obj.type == 'POINTCLOUD':
        if "radius" not in obj.data.attributes:
            obj.data.attributes.new("radius", 'FLOAT', 'POINT')
        obj.data.attributes["radius"].data.foreach_set("value", np.full(len(obj.data.points), radius, np.float32))
        obj.data.materials.clear()
        obj.data.materials.append(mat)
        return
    add_points_display(obj, radius, mat, tx)


def setup_mesh(obj, tx: DataTransaction | None = None) -> None:
    """Smooth-shade a mesh and give it the scan material (keeps materials it already has)."""
    mesh = obj.data
    if hasattr(mesh, "shade_smooth"):
        mesh.shade_smooth()
    else:                                     # before 4.1
        mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))
    if not len(mesh.materials) or all(m is None for m in mesh.materials):
        mesh.materials.clear()
        mesh.materials.append(scan_material(_has_attribute(obj, COLOR_ATTRIBUTE),
                                            _has_attribute(obj, "intensity"), tx))


def point_radius(obj, options: FilmOptions) -> float:
    """Point radius for an object: the option, or ``point_radius_scale`` times its spacing."""
    if options.point_radius:
        return options.point_radius
    data = obj.data
    n = len(data.vertices) if obj.type == 'MESH' else len(data.points)
    pos = np.empty(n * 3, np.float32)
    data.attributes["position"].data.foreach_get("vector", pos)
    pos = pos.reshape(-1, 3) * np.array(obj.scale)
    spacing = estimate_point_spacing(pos)
    return max(options.point_radius_scale * spacing, 1e-4)


# --------------------------------------------------------------------------- world and lights

def _sun_direction(elevation, azimuth):
    el, az = math.radians(elevation), math.radians(azimuth)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def setup_world(scene, options: FilmOptions, tx: DataTransaction | None = None):
    """World lighting: the environment map if given, else a Hosek-Wilkie sky matching the sun."""
    world = bpy.data.worlds.new("ScanReel World")
    if tx is not None:
        tx.add(world)
    nt = _new_tree(world)
    nodes, links = nt.nodes, nt.links
    for n in list(nodes):
        nodes.remove(n)
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = options.environment_strength
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if options.environment is not None:
        img = bpy.data.images.load(str(Path(options.environment).resolve()), check_existing=True)
        if tx is not None:
            tx.add(img)
        if img.size[0] == 0:                  # loading is lazy: size forces it
            raise FilmError(f"{options.environment}: cannot read this environment map")
        env = nodes.new("ShaderNodeTexEnvironment")
        env.image = img
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.inputs["Rotation"].default_value[2] = math.radians(options.sun_azimuth)
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], env.inputs["Vector"])
        links.new(env.outputs["Color"], bg.inputs["Color"])
    else:
        sky = nodes.new("ShaderNodeTexSky")
        sky.sky_type = 'HOSEK_WILKIE'
        sky.sun_direction = tuple(_sun_direction(options.sun_elevation, options.sun_azimuth))
        sky.turbidity = 2.5
        links.new(sky.outputs["Color"], bg.inputs["Color"])
        # The analytic sky is bright (a clear noon); scale it to a pleasant fill.
        bg.inputs["Strength"].default_value = 0.3 * options.environment_strength
    scene.world = world
    return world


def add_lights(scene, bounds, options: FilmOptions, collection, tx: DataTransaction | None = None):
    """A sun (when its strength > 0) and rectangle area lights just under the top of ``bounds``."""
    lights = []
    if options.sun_strength > 0:
        sun = bpy.data.lights.new("ScanReel Sun", 'SUN')
        sun.energy = options.sun_strength
        sun.angle = math.radians(0.53)
        obj = bpy.data.objects.new("ScanReel Sun", sun)
        for idb in (sun, obj):
            tx and tx.add(idb)
        d = _sun_direction(options.sun_elevation, options.sun_azimuth)
        # A sun shines along its local -Z: rotate -Z onto -d.
        q = cpath.look_at_quaternions(np.zeros((1, 3)), -d[None])[0]
        obj.rotation_mode = 'QUATERNION'
        obj.rotation_quaternion = q
        collection.objects.link(obj)
        lights.append(obj)
    if options.area_lights and options.area_power > 0:
        lo, hi = bounds
        size = hi - lo
        long_axis = 0 if size[0] >= size[1] else 1
        n = 2 if size[long_axis] > 1.5 * size[1 - long_axis] else 1
        for k in range(n):
            centre = (lo + hi) / 2
            if n == 2:
                centre[long_axis] = lo[long_axis] + size[long_axis] * (0.27 + 0.46 * k)
            centre[2] = lo[2] + 0.85 * size[2]
            light = bpy.data.lights.new(f"ScanReel Area {k + 1}", 'AREA')
            light.shape = 'RECTANGLE'
            sx = max(0.4 * size[0] / (n if long_axis == 0 else 1), 0.1)
            sy = max(0.4 * size[1] / (n if long_axis == 1 else 1), 0.1)
            light.size, light.size_y = float(sx), float(sy)
            light.energy = float(options.area_power * sx * sy)
            obj = bpy.data.objects.new(light.name, light)
            for idb in (light, obj):
                tx and tx.add(idb)
            obj.location = centre            # area lights point down (-Z) by default
            collection.objects.link(obj)
            lights.append(obj)
    return lights


def setup_color_management(scene, options: FilmOptions) -> None:
    vs = scene.view_settings
    for transform in ("AgX", "Filmic", "Standard"):
        try:
            vs.view_transform = transform
            break
        except TypeError:
            continue
    vs.look = 'None'
    vs.exposure = options.exposure
    vs.gamma = 1.0


# --------------------------------------------------------------------------- render settings

def engine_id(engine: str) -> str:
    """Blender's engine identifier for CYCLES / EEVEE / WORKBENCH on this version."""
    if engine == "CYCLES":
        return "CYCLES"
    if engine == "WORKBENCH":
        return "BLENDER_WORKBENCH"
    # 4.2-4.x call the new EEVEE BLENDER_EEVEE_NEXT; 5.0 renamed it back to BLENDER_EEVEE.
    return "BLENDER_EEVEE_NEXT" if bpy.app.version < (4, 5, 0) else "BLENDER_EEVEE"


def configure_render(scene, options: FilmOptions, fps: float = 24.0) -> None:
    """Set every render setting explicitly (a .blend's own settings never leak in)."""
    r = scene.render
    r.engine = engine_id(options.engine)
    r.resolution_x, r.resolution_y = options.resolution
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.fps, r.fps_base = _fps_pair(fps)
    r.use_stamp = False
    r.use_file_extension = False            # we always give the exact (temporary) file name
    r.use_overwrite = True
    r.use_placeholder = False
    r.film_transparent = False
    r.use_motion_blur = False
    if hasattr(r, "use_persistent_data"):
        r.use_persistent_data = True        # keep the BVH between frames: only the camera moves
    if options.engine == "CYCLES":
        c = scene.cycles
        c.device = 'CPU'
        c.samples = options.samples
        # Adaptive sampling's filter passes cost more than they save at low sample counts.
        c.use_adaptive_sampling = options.samples >= 64
        c.seed = options.seed
        c.use_animated_seed = False
        c.max_bounces = options.max_bounces
        c.diffuse_bounces = min(3, options.max_bounces)
        c.glossy_bounces = min(2, options.max_bounces)
        c.transmission_bounces = 2
        c.transparent_max_bounces = 4
        c.caustics_reflective = c.caustics_refractive = False
        c.use_denoising = options.denoise
        if options.denoise:
            c.denoiser = 'OPENIMAGEDENOISE'
            if hasattr(c, "denoising_use_gpu"):
                c.denoising_use_gpu = False
    elif options.engine == "EEVEE":
        scene.eevee.taa_render_samples = options.samples
    else:
        shading = scene.display.shading
        shading.light = 'STUDIO'
        shading.color_type = 'VERTEX'
        scene.display.render_aa = '8'
    vl = scene.view_layers[0]
    exr = options.format == "exr"
    vl.use_pass_z = exr
    vl.use_pass_normal = exr
    im = r.image_settings
    if exr:
        if hasattr(im, "media_type"):
            im.media_type = 'MULTI_LAYER_IMAGE'
        im.file_format = 'OPEN_EXR_MULTILAYER'
        im.color_depth = '32'               # depth in metres needs full floats
        im.exr_codec = 'ZIP'
    else:
        if hasattr(im, "media_type"):
            im.media_type = 'IMAGE'
        im.file_format = 'PNG'
        im.color_mode = 'RGB'
        im.color_depth = '8'
        im.compression = 15


def _fps_pair(fps: float) -> tuple[int, float]:
    """Blender's (fps, fps_base) for a frame rate (29.97 -> (30, 1.001))."""
    whole = round(fps)
    if abs(fps - whole) < 1e-6:
        return int(whole), 1.0
    return int(math.ceil(fps)), math.ceil(fps) / fps


# --------------------------------------------------------------------------- film scene

@dataclass
class FilmScene:
    """What :func:`build_film_scene` made."""

    camera: object
    samples: cpath.CameraSamples
    lights: list
    world: object
    n_points_objects: int
    n_mesh_objects: int
    build_seconds: float


def ensure_camera(scene, name="ScanReel Camera", tx: DataTransaction | None = None):
    """The scene camera, created when the scene has none."""
    if scene.camera is not None:
        return scene.camera
    cam = bpy.data.cameras.new(name)
    obj = bpy.data.objects.new(name, cam)
    if tx is not None:
        tx.add(cam)
        tx.add(obj)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def apply_path(scene, cam_obj, path: cpath.CameraPath, offset=None) -> cpath.CameraSamples:
    """Key ``cam_obj`` along ``path`` (common frame; the scene offset is subtracted)."""
    samples = cpath.sample_path(path)
    offset = scene_offset(scene) if offset is None else offset
    camera_bridge.key_camera(cam_obj, samples, offset)
    start, end = path.frame_range
    scene.frame_start, scene.frame_end = start, end
    scene.render.fps, scene.render.fps_base = _fps_pair(path.fps)
    return samples


def build_film_scene(scene, path: cpath.CameraPath, options: FilmOptions) -> FilmScene:
    """Dress the scene for a film: materials, points, lights, world, camera, render settings.

    All-or-nothing: on an exception every datablock made here is removed again.
    The scan objects themselves are only given modifiers/materials, never replaced.
    """
    options.validate()
    t0 = time.perf_counter()
    points, meshes = film_objects(scene)
    if not points and not meshes:
        raise FilmError("the scene has no scan points or meshes to film")
    if options.mode == "points" and not points:
        raise FilmError("--mode points: the scene has no point objects")
    if options.mode == "mesh" and not meshes:
        raise FilmError("--mode mesh: the scene has no mesh objects")
    visible = []
    with DataTransaction() as tx:
        for obj in points:
            show = options.mode in ("points", "both")
            obj.hide_render = not show
            if show:
                setup_points(obj, point_radius(obj, options), tx)
                visible.append(obj)
        for obj in meshes:
            show = options.mode in ("mesh", "both")
            obj.hide_render = not show
            if show:
                setup_mesh(obj, tx)
                visible.append(obj)
        collection = scene.collection
        bounds = scene_bounds(visible)
        world = setup_world(scene, options, tx)
        lights = add_lights(scene, bounds, options, collection, tx)
        setup_color_management(scene, options)
        cam = ensure_camera(scene, tx=tx)
        samples = apply_path(scene, cam, path)
        diag = float(np.linalg.norm(bounds[1] - bounds[0]))
        cam.data.clip_start = max(0.01, diag * 1e-4)
        cam.data.clip_end = max(100.0, diag * 3)
        cam.data.sensor_fit = 'AUTO'
        configure_render(scene, options, path.fps)
    return FilmScene(cam, samples, lights, world, sum(not o.hide_render for o in points),
                     sum(not o.hide_render for o in meshes), time.perf_counter() - t0)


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
                w2c, w2ndc = exr_camera_matrices(scene, scene.camera)
                tmp2 = out_dir / f".{final.stem}.part-{os.getpid()}h{final.suffix}"
                write_exr_header(tmp, tmp2, {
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


# --------------------------------------------------------------------------- contact sheet

def _png_bytes(rgb: np.ndarray) -> bytes:
    """Encode (h, w, 3) uint8 as PNG (stdlib zlib; no image library in Blender's Python)."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return PNG_MAGIC + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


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
    img = bpy.data.images.load(str(path))
    try:
        w, h = img.size
        buf = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(buf)
    finally:
        bpy.data.images.remove(img)
    return buf.reshape(h, w, 4)[::-1, :, :3]


def contact_sheet(paths, out_path: Path, columns: int = 6, thumb_width: int = 160) -> Path | None:
    """One PNG of frame thumbnails in reading order (every frame when few, else evenly picked)."""
    paths = [Path(p) for p in paths if is_complete(Path(p))]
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
    out_path = Path(out_path)
    tmp = out_path.with_name(f".{out_path.name}.part-{os.getpid()}")
    tmp.write_bytes(_png_bytes((np.clip(sheet, 0, 1) * 255 + 0.5).astype(np.uint8)))
    os.replace(tmp, out_path)
    return out_path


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
                progress=print) -> tuple[Path | None, Path | None]:
    """After a shot's frames: the contact sheet (when something new was rendered) and, for
    ``mp4``, the movie once every frame of the path exists. Returns (contact sheet, movie)."""
    first, last = path.frame_range
    step = options.frame_step
    all_frames = [frame_path(out_dir, f, options.format) for f in range(first, last + 1, step)]
    sheet = movie = None
    if options.contact_sheet and rendered_any:
        sheet = contact_sheet(all_frames, out_dir / "contact_sheet.png")
    if options.format == "mp4" and all(is_complete(p) for p in all_frames):
        movie = out_dir / f"{out_dir.name}.mp4"
        if rendered_any or not movie.is_file():
            progress(f"encoding {movie.name} ({len(all_frames)} frames, FFMPEG H.264)")
            encode_mp4(all_frames, movie, path.fps / step)
    return sheet, movie


def render_shot(scene, path: cpath.CameraPath, options: FilmOptions, out_dir: Path,
                progress=print) -> FilmReport:
    """Render one camera path's frames (within ``options.frames``), then the contact sheet and
    (for ``mp4``, once every frame of the path exists) the movie."""
    report = render_frames(scene, out_dir, shot_frames(path, options), options.format, progress)
    t0 = time.perf_counter()
    report.contact_sheet, report.movie = finish_shot(path, options, out_dir, bool(report.rendered), progress)
    report.io_seconds += time.perf_counter() - t0
    rendered = report.seconds.values()
    mean = (sum(rendered) / len(report.seconds)) if report.seconds else 0.0
    progress(f"{out_dir.name}: {len(report.rendered)} rendered, {len(report.skipped)} skipped, "
             f"{report.total_seconds:.1f} s ({mean:.2f} s/frame)"
             + (f"; contact sheet {report.contact_sheet}" if report.contact_sheet else "")
             + (f"; movie {report.movie}" if report.movie else ""))
    return report


def film_metadata(report: FilmReport, path: cpath.CameraPath, options: FilmOptions) -> dict:
    return {"path": path.name, "frames": report.frames, "rendered": report.rendered,
            "skipped": report.skipped, "engine": options.engine, "samples": options.samples,
            "resolution": list(options.resolution), "format": options.format, "mode": options.mode,
            "seconds": {str(k): round(v, 3) for k, v in report.seconds.items()}}


def write_json(path: Path, doc: dict) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part-{os.getpid()}")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)


# --------------------------------------------------------------------------- inputs and the film

MESH_IMPORTERS = {
    ".obj": ("wm", "obj_import"),
    ".stl": ("wm", "stl_import"),
    ".glb": ("import_scene", "gltf"),
    ".gltf": ("import_scene", "gltf"),
}


def _ply_has_faces(path: Path) -> bool:
    """True when a PLY header declares a non-empty face element (a mesh, not a scan)."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if not head.startswith(b"ply"):
        return False
    for line in head.split(b"end_header")[0].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return int(parts[2]) > 0
    return False


def _import_with_blender(path: Path, kind: str):
    """Run one of Blender's importers; return the objects it created."""
    before = set(bpy.data.objects)
    if kind == "ply":
        result = bpy.ops.wm.ply_import(filepath=str(path))
    else:
        category, op = MESH_IMPORTERS[path.suffix.lower()]
        result = getattr(getattr(bpy.ops, category), op)(filepath=str(path))
    if 'FINISHED' not in result:
        raise FilmError(f"{path}: Blender could not import this file")
    return [o for o in bpy.data.objects if o not in before]


def _scan_objects(scan_set, path, progress):
    """Scan set -> Blender objects through the importer's object contract."""
    try:
        from .ops_import import create_scan_objects
    except ImportError:
        raise FilmError(f"{path}: the scan importer (ops_import.create_scan_objects) is not "
                        "available in this build") from None
    root, objects = create_scan_objects(bpy.context, scan_set, Path(path).stem, per_station=True)
    return [root] + list(objects)


def load_inputs(paths, options: FilmOptions, progress=print, target_ratio: float = 0.25) -> list:
    """Bring inputs into the current scene: one ``.blend`` (opened), scans, meshes.

    Scan files go through :func:`addon.formats.read` and the importer's object contract; in
    ``mesh``/``both`` mode they are also meshed (:func:`mesh_scans`). Meshes (PLY with faces,
    OBJ, STL, glTF) use Blender's own importers. Raises :class:`FilmError` naming a missing or
    unsupported file before anything is loaded.
    """
    paths = [Path(p) for p in paths]
    for p in paths:
        if not p.exists():
            raise FilmError(f"{p}: input not found")
    blends = [p for p in paths if p.suffix.lower() == ".blend"]
    if len(blends) > 1:
        raise FilmError("give at most one .blend input")
    from ..formats import supported_extensions
    scan_exts = set(supported_extensions())
    for p in paths:
        ext = p.suffix.lower()
        if ext not in scan_exts and ext not in MESH_IMPORTERS and ext != ".blend":
            raise FilmError(f"{p}: unsupported input type {ext or '(none)'!r}; use a .blend, a scan "
                            f"({' '.join(sorted(scan_exts))}) or a mesh ({' '.join(sorted(MESH_IMPORTERS))})")
    objects = []
    if blends:
        t0 = time.perf_counter()
        bpy.ops.wm.open_mainfile(filepath=str(blends[0].resolve()))
        progress(f"opened {blends[0]} ({time.perf_counter() - t0:.1f} s)")
        objects.extend(bpy.context.scene.objects)
    for p in paths:
        ext = p.suffix.lower()
        if ext == ".blend":
            continue
        t0 = time.perf_counter()
        if ext in MESH_IMPORTERS or (ext == ".ply" and _ply_has_faces(p)):
            made = _import_with_blender(p, "ply" if ext == ".ply" else "mesh")
            objects.extend(made)
            progress(f"imported mesh {p.name}: {len(made)} object(s) ({time.perf_counter() - t0:.1f} s)")
            continue
        from ..formats import read
        scan_set = read(p)
        progress(f"read {p.name}: {scan_set.n_points:,} points, {len(scan_set.scans)} station(s) "
                 f"({time.perf_counter() - t0:.1f} s)")
        if options.mode in ("points", "both"):
            t0 = time.perf_counter()
            objects.extend(_scan_objects(scan_set, p, progress))
            progress(f"created point objects ({time.perf_counter() - t0:.1f} s)")
        if options.mode in ("mesh", "both"):
            if options.mode == "both" and not _meshing_available():
                progress(f"{p.name}: meshing (addon.core.scanmesh) is not available in this build; "
                         "showing the points only")
                continue
            objects.append(mesh_scans(scan_set, p.stem, target_ratio, progress=progress))
    return objects


def _meshing_available() -> bool:
    try:
        from ..core import scanmesh  # noqa: F401
    except ImportError:
        return False
    return True


def mesh_scans(scan_set, name: str, target_ratio: float = 0.25, progress=print):
    """Mesh a scan set (our Delaunay), simplify it (quadric) and add it as a smooth mesh object
    carrying ``Col``/``intensity`` and ``scanreel_offset``."""
    try:
        from ..core.scanmesh import mesh_scan_set
    except ImportError:
        raise FilmError("meshing (addon.core.scanmesh.mesh_scan_set) is not available in this build; "
                        "use --mode points") from None
    from ..core.simplify import simplify
    from ..formats import recentre_offset
    from .mesh_bridge import new_mesh, new_object

    t0 = time.perf_counter()
    positions, triangles, birth = mesh_scan_set(scan_set)[:3]
    progress(f"meshed {name}: {len(triangles):,} triangles ({time.perf_counter() - t0:.1f} s)")
    attrs = {}
    if scan_set.colors is not None:
        attrs["colors"] = scan_set.colors[birth]
    if scan_set.intensity is not None:
        attrs["intensity"] = scan_set.intensity[birth]
    if target_ratio < 1.0:
        t0 = time.perf_counter()
        n_before = len(triangles)
        positions, triangles, birth2 = simplify(positions, triangles, target_ratio=target_ratio,
                                                method="quadric", attributes=dict(attrs),
                                                what=name)[:3]
        attrs = {k: v[birth2] for k, v in attrs.items()}
        progress(f"simplified {name}: {n_before:,} -> {len(triangles):,} triangles "
                 f"({time.perf_counter() - t0:.1f} s)")
    scene = bpy.context.scene
    has_offset = scene.get("scanreel_offset") is not None or any(
        o.get("scanreel_offset") is not None for o in scene.objects)
    # One offset for the whole scene: the camera path is shifted by a single vector.
    offset = scene_offset(scene) if has_offset else np.asarray(recentre_offset(positions), np.float64)
    point_attributes = {}
    if "colors" in attrs:
        point_attributes[COLOR_ATTRIBUTE] = attrs["colors"]
    if "intensity" in attrs:
        point_attributes["intensity"] = attrs["intensity"]
    with DataTransaction() as tx:
        mesh = tx.add(new_mesh(f"{name} mesh", positions - offset, triangles, point_attributes))
        obj = new_object(f"{name} mesh", mesh, tx=tx)
        obj["scanreel_offset"] = [float(v) for v in offset]
        obj["scanreel_source"] = str(scan_set.source)
    return obj


def camera_path_files(paths=None) -> list[Path]:
    """The given camera path files, or every ``camera_paths/*.json`` (the demo film's shots)."""
    if paths:
        return [Path(p) for p in paths]
    found = sorted(CAMERA_PATHS_DIR.glob("*.json"))
    if not found:
        raise FilmError(f"no camera paths in {CAMERA_PATHS_DIR}")
    return found


def build_demo_scene(options: FilmOptions, n_points: int | None = None, cache_dir=None,
                     target_ratio: float = 0.25, progress=print) -> list:
    """The default film's scene: scan the procedural theatre, import it, mesh and simplify it."""
    try:
        from ..formats import demo_scan as demo
    except ImportError:
        raise FilmError("the demo site (addon.core.demo) is not available in this build; "
                        "pass --input with a scan, mesh or .blend") from None
    if options.mode != "points":
        if not _meshing_available():
            progress("meshing (addon.core.scanmesh) is not available in this build: "
                     "the demo film shows the scan points instead")
            options.mode = "points"
    t0 = time.perf_counter()
    kwargs = {} if n_points is None else {"n_points": n_points}
    last = [-1.0]

    def scan_progress(fraction, message=""):
        if fraction - last[0] >= 0.25 or fraction >= 1.0:
            last[0] = fraction
            progress(f"  scanning the demo theatre: {100 * fraction:.0f} % {message}".rstrip())

    scan_path = Path(demo.default_scan_path(cache_dir=cache_dir, progress=scan_progress, **kwargs))
    progress(f"demo scan: {scan_path} ({time.perf_counter() - t0:.1f} s)")
    return load_inputs([scan_path], options, progress, target_ratio)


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
    """Join the shots' frames, in path order, into one MP4 once every shot's movie exists."""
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
    progress(f"encoding {out_path.name} ({len(frames)} frames from {len(reports)} shots)")
    return encode_mp4(frames, out_path, rates.pop() / step)


def run_film(inputs, path_files, options: FilmOptions, progress=print, demo_points=None,
             target_ratio: float = 0.25) -> FilmResult:
    """The whole film: load inputs (or the demo site), dress the scene, render every shot.

    Each camera path is one shot, rendered into ``options.output / <path stem>``. Returns a
    :class:`FilmResult`; raises :class:`FilmError` (or a :class:`CameraPathError`) with a
    one-line message on bad input.
    """
    t_all = time.perf_counter()
    options.validate()
    paths = []
    for pf in camera_path_files(path_files):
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
    reports = []
    build_seconds = 0.0
    film_scene = None
    for pf, path in paths:
        t0 = time.perf_counter()
        if film_scene is None:
            film_scene = build_film_scene(scene, path, options)
            progress(f"scene: {film_scene.n_points_objects} point object(s), {film_scene.n_mesh_objects} "
                     f"mesh object(s), {len(film_scene.lights)} light(s), {options.engine} "
                     f"{options.resolution[0]}x{options.resolution[1]} {options.samples} spp "
                     f"({time.perf_counter() - t0:.2f} s)")
        else:
            apply_path(scene, film_scene.camera, path)
            configure_render(scene, options, path.fps)
        build_seconds += time.perf_counter() - t0
        start, end = path.frame_range
        progress(f"shot {pf.stem}: frames {start}-{end} at {path.fps:g} fps")
        report = render_shot(scene, path, options, Path(options.output) / pf.stem, progress)
        write_json(report.out_dir / "film.json", film_metadata(report, path, options))
        reports.append(report)
    if options.format == "mp4" and len(reports) > 1:
        _encode_whole_film(reports, [path for _, path in paths], options.frame_step,
                           Path(options.output) / "film.mp4", progress)
    total = time.perf_counter() - t_all
    n_rendered = sum(len(r.rendered) for r in reports)
    n_skipped = sum(len(r.skipped) for r in reports)
    progress(f"film done: {len(reports)} shot(s), {n_rendered} frame(s) rendered, {n_skipped} skipped, "
             f"{total:.1f} s total (load {load_seconds:.1f} s, build {build_seconds:.2f} s) -> {options.output}")
    return FilmResult(reports, build_seconds, load_seconds, total)
