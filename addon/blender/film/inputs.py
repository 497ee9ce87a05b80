"""Inputs of a film: a ``.blend``, scan files (read, imported, meshed through
:mod:`addon.core.reconstruct`) and meshes (Blender's importers), or the demo site; and the
camera path files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import bpy

from ...formats.mesh_files import MESH_IMPORTERS
from ...formats.ply import ply_has_faces
from ..mesh_bridge import COLOR_ATTRIBUTE, DataTransaction
from ..scan_objects import SOURCE, get_offset, set_scan_properties
from .options import CAMERA_PATHS_DIR, SHOW_POINTS, STATIONS, FilmError, FilmOptions
from .scene import scene_offset

# --------------------------------------------------------------------------- inputs and the film

def _importer_axes(up_axis: str) -> dict:
    """Blender's importer ``forward_axis``/``up_axis`` for the rotation that
    :func:`addon.core.up_axis.up_rotation` gives, so a scan and its mesh in one film line up:
    the file axes that rotation takes to +Y and +Z (its rows 1 and 2)."""
    from ...core.up_axis import up_rotation

    rotation = up_rotation(up_axis)

    def name(row):
        k = int(np.argmax(np.abs(row)))
        return ("NEGATIVE_" if row[k] < 0 else "") + "XYZ"[k]
    return {"forward_axis": name(rotation[1]), "up_axis": name(rotation[2])}


def _import_with_blender(path: Path, kind: str, up_axis: str = "auto"):
    """Run one of Blender's importers; return the objects it created.

    An explicit ``up_axis`` other than Z reaches the importers that take one (PLY, OBJ, STL);
    glTF is Y-up by definition and its importer turns it already. "auto" stands the imported
    objects on the side they rest on (:func:`_stand_up`).
    """
    before = set(bpy.data.objects)
    axes = {}
    if up_axis.upper() not in ("AUTO", "Z") and path.suffix.lower() not in (".glb", ".gltf"):
        axes = _importer_axes(up_axis)
    if kind == "ply":
        result = bpy.ops.wm.ply_import(filepath=str(path), **axes)
    else:
        category, op = MESH_IMPORTERS[path.suffix.lower()]
        result = getattr(getattr(bpy.ops, category), op)(filepath=str(path), **axes)
    if 'FINISHED' not in result:
        raise FilmError(f"{path}: Blender could not import this file")
    made = [o for o in bpy.data.objects if o not in before]
    if up_axis.upper() == "AUTO" and path.suffix.lower() not in (".glb", ".gltf"):
        turned = _stand_up(made)
        if turned != "Z":
            for obj in made:
                obj["scanreel_up_axis"] = turned      # said in the film's log
    return made


def _stand_up(objects) -> str:
    """Turn imported mesh objects so that the side they rest on is down
    (:func:`addon.core.up_axis.resting_up_axis` over all their vertices, in world space): a
    Y-up file (the Stanford bunny's PLY) no longer lies on its side. Returns the file axis that
    was turned up ("Z": nothing turned)."""
    from mathutils import Matrix

    from ...core.up_axis import resting_up_axis, up_rotation
    from ..mesh_bridge import mesh_positions

    meshes = [o for o in objects if o.type == 'MESH' and len(o.data.vertices)]
    if not meshes:
        return "Z"
    world = [mesh_positions(o.data) @ np.array(o.matrix_world)[:3, :3].T + np.array(o.matrix_world)[:3, 3]
             for o in meshes]
    axis = resting_up_axis(np.concatenate(world))
    if axis != "Z":
        turn = Matrix(np.pad(up_rotation(axis), ((0, 1), (0, 1))).tolist())
        turn[3][3] = 1.0
        for obj in objects:
            if obj.parent is None:           # children follow their parents
                obj.matrix_world = turn @ obj.matrix_world
    return axis


def _scan_objects(scan_set, path, progress):
    """Scan set -> Blender objects through the importer's object contract."""
    from ..ops_import import create_scan_objects

    root, objects = create_scan_objects(bpy.context, scan_set, Path(path).stem, per_station=True)
    return ([root] if root is not None else []) + list(objects)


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
    from ...formats import supported_extensions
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
        if ext in MESH_IMPORTERS or (ext == ".ply" and ply_has_faces(p)):
            made = _import_with_blender(p, "ply" if ext == ".ply" else "mesh", options.up_axis)
            for obj in made:
                obj[SOURCE] = str(p)          # a film object (film_objects), like imported scans
            objects.extend(made)
            turned = made[0].get("scanreel_up_axis") if made else None
            progress(f"imported mesh {p.name}: {len(made)} object(s)"
                     + (f", its {turned} axis turned up (the side it rests on down)" if turned else "")
                     + f" ({time.perf_counter() - t0:.1f} s)")
            continue
        from ...formats import read
        scan_set = read(p, up_axis=options.up_axis)
        turned = scan_set.metadata.get("up_axis")
        progress(f"read {p.name}: {scan_set.n_points:,} points, {len(scan_set.scans)} station(s)"
                 + (f", its {turned} axis turned up" if turned else "")
                 + f" ({time.perf_counter() - t0:.1f} s)")
        if options.register and len(scan_set.scans) > 1:
            from ..ops_register import register_scan_set
            from .options import REGISTER_METHODS

            t0 = time.perf_counter()
            try:   # prints the residual report; a failure stops the film with its message
                scan_set, _ = register_scan_set(scan_set, REGISTER_METHODS[options.register],
                                                options.marker_radius, options.register_report)
            except ValueError as exc:
                raise FilmError(f"{p}: stations not registered: {exc}") from None
            progress(f"registered {len(scan_set.scans)} stations of {p.name} ({options.register}, "
                     f"{time.perf_counter() - t0:.1f} s)")
        mesh = None
        if options.mode in ("mesh", "both"):
            mesh = mesh_scans(scan_set, p.stem, target_ratio, progress=progress)
            objects.append(mesh)
        sparse = mesh is not None and not mesh.get("scanreel_surfaced", True)
        if options.mode in ("points", "both") or sparse:
            t0 = time.perf_counter()
            made = _scan_objects(scan_set, p, progress)
            if sparse:    # a film of the few triangles alone would show next to nothing
                for obj in made:
                    obj[SHOW_POINTS] = True
                progress(f"{p.name}: the mesh covers little of the scan; the film shows its points too")
            objects.extend(made)
            progress(f"created point objects ({time.perf_counter() - t0:.1f} s)")
    return objects


def mesh_scans(scan_set, name: str, target_ratio: float = 0.25, progress=print):
    """Mesh a scan set (our Delaunay), simplify it (quadric) through
    :func:`addon.core.reconstruct.reconstruct`, and add it as a smooth mesh object carrying
    ``Col``/``intensity`` and ``scanreel_offset``."""
    from ...core.reconstruct import reconstruct, surfaced
    from ...formats import recentre_offset
    from ..mesh_bridge import new_mesh, new_object

    rec = reconstruct(scan_set, target_ratio, name=name, progress=progress)
    positions, triangles, attrs = rec.positions, rec.triangles, rec.attributes
    scene = bpy.context.scene
    has_offset = get_offset(scene) is not None or any(get_offset(o) is not None for o in scene.objects)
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
        set_scan_properties(obj, scan_set, None, offset)
        # the stations, so generated shots (walkthrough, the scanner's side) work in mesh mode too
        obj[STATIONS] = {sc.name: [float(v) for v in sc.origin] for sc in scan_set.scans}
        obj["scanreel_surfaced"] = surfaced(rec, scan_set.n_points)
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
    from ...formats import demo_scan as demo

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
