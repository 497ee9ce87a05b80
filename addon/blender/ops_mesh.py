"""Mesh sub-panel of the ScanReel sidebar: settings and the triangulate operator.

``object.scanreel_triangulate`` turns the active scan object (a vertex-only mesh made by the
importer, see the object contract in ``scan_objects``) or its selected vertices into a triangle
mesh with :func:`addon.core.scanmesh.mesh_scan_set`. With several scan objects selected (one
per station) they are meshed together: fused into one surface by default (:mod:`addon.core.fuse`),
or each on its own and joined. The station pose, origin and grid come
from the object's ``scanreel_*`` custom properties and ``grid_index`` attribute; ``Col``,
``intensity`` and the other point attributes follow the kept vertices through
``birth_vertex``. The result is a new object beside the scan; the scan is hidden, kept or
removed as asked. Everything is built inside a :class:`DataTransaction`, so an error leaves
the scene exactly as it was.
"""

import math
import time

import bpy
from bpy.app.translations import pgettext_rpt as rpt_
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

from .ops_common import cancelled, finished, poll_active_mesh
from .panels import ScanReelSubPanelMixin, settings_operator, split_layout
from .scan_objects import CARRIED, GRID_ATTRIBUTE, STATION_ATTRIBUTE, get_offset, set_offset

PROJECTION_ITEMS = (
    ('AUTO', "Auto", "Grid for structured scans, scanner directions when the station origin is "
     "among the points, otherwise XY"),
    ('SPHERICAL', "Scanner", "Beam directions (azimuth, elevation) about the station origin: full "
     "3D for terrestrial scans"),
    ('PLANE', "Best-Fit Plane", "The least-squares plane of the points: walls, facades, objects "
     "scanned from one side"),
    ('XY', "XY (Terrain)", "Ground plan, 2.5D as in the seed paper: terrain and aerial data"),
)
SOURCE_ITEMS = (
    ('HIDE', "Hide Scan", "Keep the scan object but hide it in the viewport and render"),
    ('KEEP', "Keep Scan", "Keep the scan object visible"),
    ('REPLACE', "Replace Scan", "Delete the scan object once the mesh is made"),
)
#: point attributes that are not carried to the mesh
_SKIPPED_ATTRIBUTES = {GRID_ATTRIBUTE, STATION_ATTRIBUTE}


class _TriangulateProps:
    """Properties shared by the scene settings and the operator (same names)."""

    projection: EnumProperty(name="Projection", description="Domain in which the points are "
                             "triangulated", items=PROJECTION_ITEMS, default='AUTO')
    use_grid: BoolProperty(name="Use Scan Grid", description="Mesh structured scans (PTX, E57) "
                           "straight from their row and column grid", default=True)
    max_edge_factor: FloatProperty(name="Max Edge Factor", description="Drop triangles with an "
                                   "edge longer than this many times range times angular step "
                                   "(depth jumps); 0 keeps all", default=8.0, min=0.0,
                                   soft_max=50.0)
    max_incidence: FloatProperty(name="Max Incidence", description="Drop triangles the beam meets "
                                 "at a grazing angle larger than this (90 degrees keeps all)",
                                 default=math.radians(85.0), min=0.0, max=math.radians(90.0),
                                 subtype='ANGLE')
    use_max_edge_length: BoolProperty(name="Limit Edge Length", description="Also drop triangles "
                                      "with an edge longer than a fixed length", default=False)
    max_edge_length: FloatProperty(name="Max Edge Length", description="Longest edge kept, in "
                                   "scene units", default=0.1, min=0.0, soft_max=10.0,
                                   subtype='DISTANCE', unit='LENGTH')
    only_selected: BoolProperty(name="Selected Vertices Only", description="Mesh only the "
                                "vertices selected in Edit Mode (all if none is selected)",
                                default=False)
    source: EnumProperty(name="Scan Object", description="What happens to the scan object",
                         items=SOURCE_ITEMS, default='HIDE')
    fuse_stations: BoolProperty(name="Fuse Stations", description="With several scan objects "
                                "selected (stations), make one surface: keep the best station "
                                "where they overlap and average the rest; off: each station's "
                                "own mesh, joined", default=True)
    denoise: BoolProperty(name="Denoise", description="When fusing, smooth each station along its "
                          "beams (flat walls flat, corners sharp)", default=True)
    close_holes: IntProperty(name="Close Holes", description="When fusing, close holes with at "
                             "most this many border edges (scanner dropouts); 0 keeps every hole",
                             default=24, min=0, soft_max=200)


class MeshSettings(_TriangulateProps, bpy.types.PropertyGroup):
    __slots__ = ()


def _options(owner):
    """Plain keyword arguments for :func:`mesh_scan_set` from settings or operator properties."""
    return {
        "projection": owner.projection.lower(),
        "use_grid": owner.use_grid,
        "max_edge_factor": owner.max_edge_factor or None,
        "max_incidence_deg": math.degrees(owner.max_incidence),
        "max_edge_length": owner.max_edge_length if owner.use_max_edge_length else None,
        "denoise": owner.denoise,
        "close_holes": owner.close_holes,
    }


def _station_objects(context):
    """The active scan object first, then the other selected vertex-only mesh objects."""
    active = context.active_object
    others = [o for o in context.selected_objects
              if o is not active and o.type == 'MESH' and len(o.data.polygons) == 0]
    return [active] + others


def scan_set_from_stations(objects):
    """Several scan objects (one station each) as one ScanSet, plus their shared attributes."""
    import numpy as np

    from . import scan_objects as so

    scan_set = so.scan_set_from_objects(objects, source=",".join(
        str(o.get(so.SOURCE, o.name)) for o in objects))
    per_object = [so.read_point_attributes(o.data, _SKIPPED_ATTRIBUTES) for o in objects]
    shared = set(per_object[0]).intersection(*per_object[1:])
    attributes = {}
    for name in sorted(shared):
        parts = [p[name] for p in per_object]
        if len({p.shape[1:] for p in parts}) == 1:
            attributes[name] = np.concatenate(parts)
    return scan_set, attributes


def scan_set_from_object(obj, only_selected=False):
    """The object's points as a one-station ScanSet in the common frame, plus its attributes.

    Returns
    -------
    scan_set : ScanSet
        See :func:`.scan_objects.scan_set_from_objects`.
    attributes : dict of name -> (k,) or (k, 3) array
        Point attributes of the vertices in ``scan_set`` (in its order).
    kept : (k,) int64
        Vertex index in ``obj.data`` of each point of ``scan_set``.
    notes : list of str
    """
    import numpy as np

    from . import scan_objects as so
    from .mesh_bridge import get_point_attribute

    mesh = obj.data
    n = len(mesh.vertices)
    if n < 3:
        raise ValueError(f"{obj.name}: {n} vertices, need at least 3 to triangulate")
    notes = []
    scan_set = so.scan_set_from_objects([obj], source=str(obj.get(so.SOURCE, obj.name)))
    if so.station_pose(obj)[2]:
        notes.append("object transform applied")
    attributes = so.read_point_attributes(mesh, _SKIPPED_ATTRIBUTES)
    station = get_point_attribute(mesh, so.STATION_ATTRIBUTE)
    if station is not None and len(np.unique(station)) > 1:
        notes.append("merged stations share the first station's pose")
    kept = np.arange(n)
    if only_selected:
        selected = np.zeros(n, bool)
        mesh.vertices.foreach_get("select", selected)
        if selected.any():
            kept = np.flatnonzero(selected)
            scan_set = scan_set.subset(selected)
            attributes = {k: v[selected] for k, v in attributes.items()}
            notes.append(f"{len(kept):,} selected vertices")
    return scan_set, attributes, kept, notes


class OBJECT_OT_scanreel_triangulate(_TriangulateProps, bpy.types.Operator):
    """Triangulate the active scan object into a mesh that keeps its colors and intensity"""

    bl_idname = "object.scanreel_triangulate"
    bl_label = "Triangulate Scan"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return poll_active_mesh(cls, context, "import a scan first")

    def execute(self, context):
        import numpy as np

        from ..core.progress import scaled
        from ..core.scanmesh import mesh_scan_set
        from .mesh_bridge import DataTransaction, new_mesh

        started = time.perf_counter()
        source = context.active_object
        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        try:
            stations = _station_objects(context)
            if len(stations) > 1 and not self.only_selected:
                scan_set, attributes = scan_set_from_stations(stations)
                notes = [f"{len(stations)} stations " + ("fused" if self.fuse_stations else "joined")]
            else:
                stations = [source]
                scan_set, attributes, _, notes = scan_set_from_object(source, self.only_selected)
            positions, triangles, birth = mesh_scan_set(
                scan_set, progress=scaled(lambda f, _message="": wm.progress_update(f), 0.0, 0.8),
                fuse=self.fuse_stations and len(stations) > 1, **_options(self))
            wm.progress_update(0.8)
            offset = get_offset(source, np.zeros(3))
            with DataTransaction() as tx:
                mesh = tx.add(new_mesh(source.name + "_mesh", positions - offset, triangles,
                                       {k: v[birth] for k, v in attributes.items()}))
                for material in source.data.materials:
                    mesh.materials.append(material)
                result = tx.add(bpy.data.objects.new(source.name + "_mesh", mesh))
                for key in CARRIED:
                    if key in source:
                        result[key] = source[key]
                set_offset(result, offset)
                collections = list(source.users_collection) or [context.scene.collection]
                for collection in collections:
                    collection.objects.link(result)
                result.parent = source.parent
                result.matrix_world = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
        except ValueError as exc:
            return cancelled(self, exc)
        finally:
            wm.progress_end()
        source_name = source.name
        for station in stations:
            if self.source == 'REPLACE':
                old_mesh = station.data
                bpy.data.objects.remove(station)
                if old_mesh.users == 0:
                    bpy.data.meshes.remove(old_mesh)
            else:
                if self.source == 'HIDE':
                    station.hide_set(True)
                    station.hide_render = True
                station.select_set(False)
        result.select_set(True)
        context.view_layer.objects.active = result
        seconds = time.perf_counter() - started
        note = f" ({', '.join(notes)})" if notes else ""
        return finished(self, rpt_("{:s}: {:,d} points -> {:,d} vertices, {:,d} triangles in {:.2f} s{:s}")
                        .format(source_name, scan_set.n_points, len(positions), len(triangles), seconds, note))


class VIEW3D_PT_scanreel_mesh(ScanReelSubPanelMixin, bpy.types.Panel):
    bl_label = "Mesh"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.scanreel.mesh
        layout.prop(settings, "projection")
        layout.prop(settings, "use_grid")
        col = layout.column()
        col.active = settings.projection in {'AUTO', 'SPHERICAL'}
        col.prop(settings, "max_edge_factor")
        col.prop(settings, "max_incidence")
        layout.prop(settings, "use_max_edge_length")
        col = layout.column()
        col.active = settings.use_max_edge_length
        col.prop(settings, "max_edge_length")
        layout.prop(settings, "only_selected")
        layout.prop(settings, "source")
        layout.prop(settings, "fuse_stations")
        col = layout.column()
        col.active = settings.fuse_stations
        col.prop(settings, "denoise")
        col.prop(settings, "close_holes")
        settings_operator(layout, OBJECT_OT_scanreel_triangulate.bl_idname, settings, _TriangulateProps.__annotations__,
                          icon='MOD_TRIANGULATE')


classes = (MeshSettings, OBJECT_OT_scanreel_triangulate, VIEW3D_PT_scanreel_mesh)
