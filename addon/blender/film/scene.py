"""Scene assembly: find the scan objects, measure them, and dress the scene for a film
(materials, points, lights, world, camera keys, render settings), all or nothing."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import bpy

from ...core import camera_path as cpath
from ...core.spacing import nearest_neighbour_spacing
from .. import camera_bridge
from ..mesh_bridge import DataTransaction
from ..scan_objects import get_offset
from .look import add_lights, setup_color_management, setup_mesh, setup_points, setup_world
from .options import SHOW_POINTS, STATIONS, FilmError, FilmOptions
from .render_settings import _fps_pair, configure_render

# --------------------------------------------------------------------------- scene inspection

def is_point_object(obj) -> bool:
    """A vertex-only mesh (what the importer makes) or a PointCloud."""
    return obj.type == 'POINTCLOUD' or (obj.type == 'MESH' and len(obj.data.polygons) == 0
                                        and len(obj.data.vertices) > 0)


def is_scanreel_object(obj) -> bool:
    """Made by ScanReel (an imported scan, its mesh, or a mesh the film loaded): it carries the
    scan-object contract's ``scanreel_source`` or ``scanreel_offset``."""
    from ..scan_objects import OFFSET, SOURCE

    return obj.get(SOURCE) is not None or obj.get(OFFSET) is not None


def film_objects(scene) -> tuple[list, list]:
    """(point objects, mesh objects) the film shows: ScanReel's own objects when the scene has
    any (the user's other meshes are left alone), else every point and mesh object."""
    candidates = [o for o in scene.objects if o.type in ('MESH', 'POINTCLOUD')]
    ours = [o for o in candidates if is_scanreel_object(o)]
    points, meshes = [], []
    for obj in ours or candidates:
        if is_point_object(obj):
            points.append(obj)
        elif obj.type == 'MESH' and len(obj.data.polygons):
            meshes.append(obj)
    return points, meshes


def scene_offset(scene) -> np.ndarray:
    """The common-frame offset of the scene's scan objects (zeros if none has one)."""
    for obj in scene.objects:
        offset = get_offset(obj)
        if offset is not None:
            return offset
    return get_offset(scene, np.zeros(3))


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


def point_radius(obj, options: FilmOptions, voxel: float | None = None) -> float:
    """Point radius for an object: the option, or ``point_radius_scale`` times its spacing.

    ``voxel``: the scene's density voxel (:func:`addon.core.shots.voxel_side`). A sparse cloud
    -- a few points strung along a line, spread over tens of metres -- is drawn with discs of
    at least half the square of surface each point stands for at that scale
    (:func:`addon.core.shots.point_footprints`, what the generated shots frame by), so it
    still reads as a scene; a dense scan's footprint is about its spacing, which wins.
    """
    if options.point_radius:
        return options.point_radius
    data = obj.data
    n = len(data.vertices) if obj.type == 'MESH' else len(data.points)
    pos = np.empty(n * 3, np.float32)
    data.attributes["position"].data.foreach_get("vector", pos)
    pos = pos.reshape(-1, 3) * np.array(obj.scale)
    radius = options.point_radius_scale * nearest_neighbour_spacing(pos)
    if voxel is not None and n:
        from ...core.shots import point_footprints

        radius = max(radius, 0.5 * float(np.median(point_footprints(pos, voxel=voxel))))
    return max(radius, 1e-4)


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


def _scan_objects_of(scene, objects=None):
    if objects is not None:
        return list(objects)
    points, meshes = film_objects(scene)
    return points + meshes


def _stations_and_markers(scene, offset):
    from ...core.shots import real_station
    from ..scan_objects import SOURCE, STATION, station_pose

    stations, markers = {}, {}
    for obj in scene.objects:
        if obj.get(STATION) is not None:
            origin = station_pose(obj)[1]
            if real_station(str(obj.get(SOURCE, "")), origin):
                stations[str(obj[STATION])] = origin
        elif obj.get(STATIONS) is not None:
            for name, origin in obj[STATIONS].items():
                origin = np.asarray(list(origin), np.float64)
                if real_station(str(obj.get(SOURCE, "")), origin):
                    stations.setdefault(str(name), origin)
        elif obj.type == 'EMPTY':
            # Empties mark places a path may refer to ("marker:NAME"), e.g. a statue to circle.
            markers[obj.name] = np.array(obj.matrix_world.translation, np.float64) + offset
    return stations, markers


def scene_site_frame(scene, objects=None) -> cpath.SiteFrame:
    """What a relative (schema 2) path refers to in this scene, in the common frame: the scan
    objects' bounding box (from their bound boxes, no vertex read), stations and empties."""
    offset = scene_offset(scene)
    lo, hi = scene_bounds(_scan_objects_of(scene, objects))
    stations, markers = _stations_and_markers(scene, offset)
    return cpath.SiteFrame(lo + offset, hi + offset, stations, markers)


def scene_site(scene, objects=None, max_points: int = 200_000):
    """A :class:`addon.core.shots.Site` of the scene's scan objects (their points or vertices, in
    the common frame), for generated shots and clearance checks."""
    from ...core import shots
    from ..scan_objects import SOURCE

    objs = _scan_objects_of(scene, objects)
    if not objs:
        raise FilmError("the scene has no scan points or meshes to frame")
    offset = scene_offset(scene)
    n_total = sum(len(o.data.vertices) if o.type == 'MESH' else len(o.data.points) for o in objs)
    rng = np.random.default_rng(0)
    chunks = []
    for obj in objs:
        data = obj.data
        n = len(data.vertices) if obj.type == 'MESH' else len(data.points)
        pos = np.empty(n * 3, np.float32)
        data.attributes["position"].data.foreach_get("vector", pos)
        pos = pos.reshape(-1, 3)
        keep = max(1, int(round(max_points * n / max(n_total, 1))))
        if n > keep:
            pos = pos[rng.choice(n, keep, replace=False)]
        mw = np.array(obj.matrix_world)
        chunks.append(pos.astype(np.float64) @ mw[:3, :3].T + mw[:3, 3] + offset)
    stations, markers = _stations_and_markers(scene, offset)
    sources = {str(o.get(SOURCE, "")).lower() for o in objs}
    hint = "aerial" if sources and all(src.endswith(shots.AERIAL_SUFFIXES) for src in sources) else None
    site = shots.make_site(np.concatenate(chunks), stations, markers, hint, max_points)
    # the box of every point, not just of the sample
    lo, hi = scene_bounds(objs)
    site.lo, site.hi = lo + offset, hi + offset
    return site


def resolve_for_scene(scene, path: cpath.CameraPath) -> cpath.CameraPath:
    """``path`` in site coordinates for this scene (relative schema-2 keys resolved)."""
    return path if path.is_resolved else cpath.resolve_path(path, scene_site_frame(scene))


def apply_path(scene, cam_obj, path: cpath.CameraPath, offset=None) -> cpath.CameraSamples:
    """Key ``cam_obj`` along ``path`` (common frame; the scene offset is subtracted). A path
    relative to the scan (schema 2) is resolved against the scene's scan objects first."""
    samples = cpath.sample_path(resolve_for_scene(scene, path))
    offset = scene_offset(scene) if offset is None else offset
    camera_bridge.key_camera(cam_obj, samples, offset)
    start, end = path.frame_range
    scene.frame_start, scene.frame_end = start, end
    scene.render.fps, scene.render.fps_base = _fps_pair(path.fps)
    return samples


def _hidden_by_user(obj) -> bool:
    """Hidden in the viewport (H, or Triangulate's Hide Scan) or disabled in viewports."""
    try:
        return bool(obj.hide_get() or obj.hide_viewport)
    except RuntimeError:                  # not in the view layer
        return bool(obj.hide_viewport)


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
    from ...core.shots import voxel_side

    voxel = voxel_side(*scene_bounds([o for o in points + meshes if not _hidden_by_user(o)]))
    with DataTransaction() as tx:
        for obj, show in [(o, options.mode in ("points", "both") or bool(o.get(SHOW_POINTS)))
                          for o in points] + \
                         [(o, options.mode in ("mesh", "both")) for o in meshes]:
            if _hidden_by_user(obj):
                continue                  # e.g. the scan Triangulate hid: it stays hidden
            obj.hide_render = not show
            if not show:
                continue
            if obj in points:
                setup_points(obj, point_radius(obj, options, voxel), tx)
            else:
                setup_mesh(obj, tx)
            visible.append(obj)
        if not visible:
            raise FilmError(f"nothing to film in --mode {options.mode}: the scan objects are hidden")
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
    return FilmScene(cam, samples, lights, world, sum(o in visible for o in points),
                     sum(o in visible for o in meshes), time.perf_counter() - t0)
