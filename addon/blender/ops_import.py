"""Import and export of laser scans: settings, operators, drag and drop, menus and the Import panel.

``import_scene.scanreel_points`` reads one or more files with :func:`addon.formats.read` and
builds, per file, an empty with one vertex-only mesh object per station (or one merged object).
Vertices are the common-frame positions minus a round recentring offset (survey coordinates do
not survive float32), kept in the ``scanreel_offset`` custom property; export adds it back in
float64 (the object contract and both conversions live in :mod:`.scan_objects`). Every datablock is created inside a :class:`~.mesh_bridge.DataTransaction` and linked to
the scene only once everything succeeded, so a bad file leaves the scene exactly as it was.

:func:`create_scan_objects` is the plain-function entry the film pipeline and the mesh tests use.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.app.translations import pgettext_rpt as rpt_
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, StringProperty)
from bpy_extras.io_utils import ExportHelper, ImportHelper, poll_file_object_drop

from . import scan_objects
from .mesh_bridge import DataTransaction
from .ops_register import register_scan_set, registration_properties
from .ops_common import cancelled, finished
from .panels import ScanReelSubPanelMixin, split_layout
from .scan_objects import build_scan_objects, scan_set_from_objects

EXTENSIONS = (".pts", ".ptx", ".e57", ".ply", ".conf", ".las", ".laz", ".xyz", ".txt", ".csv")
FILTER_GLOB = ";".join("*" + e for e in EXTENSIONS)
#: Offsets are reused across imports while points stay this close to them: float32 steps are
#: 0.24 mm below 2048 m, so reused offsets never cost more than a quarter millimetre.
OFFSET_REUSE_RANGE = 2048.0

SUBSAMPLE_ITEMS = (
    ('NONE', "All Points", "Keep every point"),
    ('EVERY_NTH', "Every Nth", "Keep every n-th point of each station"),
    ('RANDOM', "Random", "Keep a random fraction of the points (repeatable seed)"),
    ('VOXEL', "Voxel Grid", "Keep one point per cubic voxel"),
)


UP_AXIS_ITEMS = (
    ('Z', "Z", "Z is up (scanners level themselves: most scans)"),
    ('Y', "Y", "Y is up (many object scans and meshes)"),
    ('X', "X", "X is up"),
    ('NEGATIVE_Z', "-Z", "-Z is up"),
    ('NEGATIVE_Y', "-Y", "-Y is up"),
    ('NEGATIVE_X', "-X", "-X is up"),
    ('AUTO', "Auto", "The axis the stations turn about; where they say nothing, for PLY and point "
                     "lists, the side a compact object rests on; else Z"),
)


def _turned_bounds(bounds, identifier: str):
    """A file's (lower, upper) corners in the frame the crop box is in: turned by the Up Axis
    (a quarter turn only permutes and negates axes, so the box stays a box). AUTO is Z for the
    files whose header has bounds (LAS/LAZ: no stations to guess from)."""
    import numpy as np

    from ..core.up_axis import up_rotation

    axis = up_axis_option(identifier)
    if axis.lower() == "auto" or axis.upper() == "Z":
        return bounds
    corners = np.array([[x, y, z] for x in (bounds[0][0], bounds[1][0]) for y in (bounds[0][1], bounds[1][1])
                        for z in (bounds[0][2], bounds[1][2])], np.float64) @ up_rotation(axis).T
    return tuple(corners.min(axis=0)), tuple(corners.max(axis=0))


def up_axis_option(identifier: str) -> str:
    """An Up Axis enum identifier ('NEGATIVE_Y', 'AUTO') as :func:`addon.formats.read` takes it."""
    return "auto" if identifier == 'AUTO' else identifier.replace("NEGATIVE_", "-")


def _import_properties():
    """Import options shared by the scene settings and the operator (one definition)."""
    return {
        "per_station": BoolProperty(
            name="One Object per Station", default=True,
            description="Make one object per scanner station, under an empty named after the "
                        "file when it has several; off merges all stations of a file into one "
                        "object"),
        "as_points": BoolProperty(
            name="Show as Points", default=False,
            description="Add a Mesh to Points modifier and a material reading Col, so the cloud "
                        "renders in Cycles as spheres"),
        "point_radius": FloatProperty(
            name="Point Radius", default=0.0, min=0.0, soft_max=0.1, subtype='DISTANCE', unit='LENGTH',
            description="Radius of the rendered points; 0 estimates half the point spacing"),
        "subsample": EnumProperty(
            name="Subsample", items=SUBSAMPLE_ITEMS, default='NONE',
            description="How to thin the points while reading"),
        "every_nth": IntProperty(
            name="Every Nth", default=10, min=1, soft_max=1000,
            description="Keep one point in this many"),
        "random_fraction": FloatProperty(
            name="Fraction", default=0.1, min=1e-6, max=1.0, subtype='FACTOR',
            description="Fraction of the points to keep"),
        "voxel_size": FloatProperty(
            name="Voxel Size", default=0.01, min=1e-6, soft_max=1.0, subtype='DISTANCE', unit='LENGTH',
            description="Edge length of the voxel grid (file units)"),
        "use_crop": BoolProperty(
            name="Crop Box", default=False, description="Keep only points inside a box"),
        # Unset corners are the scan's own (see crop_box); a dropped LAS/LAZ fills them in.
        "crop_min": FloatVectorProperty(
            name="Crop Min", default=(0.0, 0.0, 0.0), size=3, subtype='XYZ', unit='LENGTH',
            description="Lower corner of the crop box in the scan's coordinates (after unit "
                        "conversion and the Up Axis turn); left unset, the scan's own lower corner"),
        "crop_max": FloatVectorProperty(
            name="Crop Max", default=(0.0, 0.0, 0.0), size=3, subtype='XYZ', unit='LENGTH',
            description="Upper corner of the crop box in the scan's coordinates (after unit "
                        "conversion and the Up Axis turn); left unset, the scan's own upper corner"),
        # Blender's importers' "Up Axis" (their identifiers), plus the stations' own say
        "up_axis": EnumProperty(
            name="Up Axis", items=UP_AXIS_ITEMS, default='Z',
            description="The file's axis that points up, turned to Blender's Z (points, normals "
                        "and station poses); Auto takes the axis the stations turn about (a "
                        "turntable's, such as the Stanford scans' Y)"),
        "convert_units": BoolProperty(
            name="Convert to Metres", default=True,
            description="Scale LAS/LAZ coordinates in feet or US survey feet (as their coordinate "
                        "system says) to metres, Blender's unit; off keeps the file's units"),
        "max_range": FloatProperty(
            name="Maximum Range", default=0.0, min=0.0, soft_max=1000.0, subtype='DISTANCE', unit='LENGTH',
            description="Drop points farther than this from their scanner; 0 keeps all"),
        "seed": IntProperty(
            name="Seed", default=0, min=0, description="Random seed of the random subsampling"),
        # Stations that arrive without poses (ops_register): register them while importing.
        **registration_properties(with_none=True),
    }


IMPORT_OPTION_NAMES = tuple(_import_properties())


class ImportSettings(bpy.types.PropertyGroup):
    """Scene-wide defaults for scan import, edited in the sidebar's Import panel"""

    __slots__ = ()
    __annotations__ = _import_properties()


#: readers that take ``convert_units`` (the formats that can name a coordinate system)
UNIT_AWARE_EXTENSIONS = (".las", ".laz", ".ply")


def _is_set(settings, name) -> bool:
    """Whether the user gave ``name`` (operators keep their properties in ``.properties``)."""
    holder = getattr(settings, "properties", settings)
    return holder.is_property_set(name)


def read_options(settings, path=None) -> dict:
    """Turn import settings (operator or PropertyGroup) into :func:`addon.formats.read` options.

    A crop corner never set stays open (the scan's own bounds): infinite in the options.
    ``convert_units`` goes only to the readers that know units (``path``'s extension).
    """
    options = {}
    if path is None or os.path.splitext(path)[1].lower() in UNIT_AWARE_EXTENSIONS:
        options["convert_units"] = bool(settings.convert_units)
    if settings.subsample == 'EVERY_NTH':
        options["every_nth"] = settings.every_nth
    elif settings.subsample == 'RANDOM':
        options["random_fraction"] = settings.random_fraction
        options["seed"] = settings.seed
    elif settings.subsample == 'VOXEL':
        options["voxel_size"] = settings.voxel_size
    if settings.use_crop:
        inf = float("inf")
        options["crop_min"] = tuple(settings.crop_min) if _is_set(settings, "crop_min") else (-inf,) * 3
        options["crop_max"] = tuple(settings.crop_max) if _is_set(settings, "crop_max") else (inf,) * 3
    if settings.max_range > 0:
        options["max_range"] = settings.max_range
    if settings.up_axis != 'Z':
        options["up_axis"] = up_axis_option(settings.up_axis)
    return options


# --------------------------------------------------------------------------------------------
# Building objects


def choose_offset(scene, positions) -> np.ndarray:
    """Recentring offset: the scene's previous one if these points are near it, else a new one."""
    from ..formats import recentre_offset
    from ..formats.filters import bounding_box

    previous = scan_objects.get_offset(scene)
    if previous is not None and len(positions):
        lo, hi = bounding_box(positions)
        if np.all(np.abs(lo - previous) < OFFSET_REUSE_RANGE) and np.all(np.abs(hi - previous) < OFFSET_REUSE_RANGE):
            return previous
    return recentre_offset(positions)


def _link(root, objects, collection):
    if root is not None:
        collection.objects.link(root)
    for obj in objects:
        collection.objects.link(obj)


def create_scan_objects(context, scan_set, name, *, per_station=True, as_points=False,
                        point_radius=None, collection=None):
    """Build the Blender objects of a scan set, all or nothing.

    Parameters
    ----------
    context : bpy.types.Context
    scan_set : addon.core.scanset.ScanSet
        Positions in the common frame (float64); recentred here.
    name : str
        Name of the empty (usually the file stem).
    per_station : bool
        One object per station (True) or one merged object.
    as_points : bool
        Add the Mesh to Points display (see :func:`.scan_objects.add_points_display`).
    point_radius : float or None
        Sphere radius; None or 0 estimates half the point spacing.
    collection : bpy.types.Collection, optional
        Where to link (default: the scene collection).

    Returns
    -------
    root_empty : bpy.types.Object or None
        The empty of a several-station scan, None when it makes one object.
    objects : list of bpy.types.Object
        One vertex-only mesh object per station (or one, named ``name``), parented to
        ``root_empty``.
    """
    if scan_set.n_points == 0:
        raise ValueError(f"{scan_set.source or name}: no points to import")
    scene = context.scene
    offset = choose_offset(scene, scan_set.positions)
    collection = collection or scene.collection
    with DataTransaction() as tx:
        root, objects = build_scan_objects(scan_set, name, tx, offset=offset, per_station=per_station,
                                           as_points=as_points, point_radius=point_radius)
        _link(root, objects, collection)
    scan_objects.set_offset(scene, offset)
    return root, objects


# --------------------------------------------------------------------------------------------
# Operators


class _Progress:
    """Window-manager progress (the cursor's percentage), silent headless where no window exists.

    ``update(step)`` marks whole steps done; ``within(step)`` returns a callback for the readers'
    fraction of the current step, so a long parse moves the bar too.
    """

    def __init__(self, context, total):
        self.wm = getattr(context, "window_manager", None)
        self.total = max(total, 1)
        self.active = False
        if self.wm is not None and getattr(context, "window", None) is not None:
            self.wm.progress_begin(0, self.total)
            self.active = True

    def update(self, value):
        if self.active:
            self.wm.progress_update(min(value, self.total))

    def within(self, step):
        """An :mod:`addon.core.progress` callback for the fraction done of step ``step``."""
        from ..core.progress import scaled

        return scaled(lambda value, _message="": self.update(value), step, step + 1)

    def end(self):
        if self.active:
            self.wm.progress_end()
            self.active = False


def _selected_paths(op):
    directory = op.directory or os.path.dirname(op.filepath)
    names = [f.name for f in op.files if f.name]
    if names:
        return [os.path.join(directory, n) for n in names]
    return [op.filepath] if op.filepath else []


class IMPORT_SCENE_OT_scanreel_points(bpy.types.Operator, ImportHelper):
    """Import laser scans (PTS, PTX, E57, PLY, Stanford .conf, LAS/LAZ, XYZ) as point objects"""

    bl_idname = "import_scene.scanreel_points"
    bl_label = "Import Laser Scan"
    bl_options = {'REGISTER', 'UNDO', 'PRESET'}

    __annotations__ = dict(_import_properties())
    # A crop box belongs to one scan: not remembered for the next import (an unset corner is
    # the scan's own, and remembered values would count as set).
    for _corner in ("crop_min", "crop_max"):
        __annotations__[_corner] = FloatVectorProperty(
            **{**__annotations__[_corner].keywords, "options": {'SKIP_SAVE'}})
    del _corner
    __annotations__.update({
        "filter_glob": StringProperty(default=FILTER_GLOB, options={'HIDDEN'}, maxlen=255),
        "files": CollectionProperty(type=bpy.types.OperatorFileListElement,
                                    options={'HIDDEN', 'SKIP_SAVE'}),
        "directory": StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'}),
        "use_scene_settings": BoolProperty(
            name="Use Scene Settings", default=False, options={'HIDDEN', 'SKIP_SAVE'},
            description="Take the options from the sidebar's Import panel"),
    })

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        _draw_options(layout, self)

    def invoke(self, context, event):
        self._copy_scene_settings(context)
        if not self.properties.is_property_set("filepath"):
            return ImportHelper.invoke(self, context, event)      # File > Import: the browser
        # Drag and drop (the FileHandler) hands the files over: like glTF, show the options in a
        # popup. Files that are not scans are left to Blender's own importers.
        return self.invoke_dropped(context)

    def invoke_dropped(self, context):
        """Drop path of :meth:`invoke`: sniff the files, hand PLY meshes to Blender's PLY importer,
        refuse what is no scan, fill the crop box with a LAS/LAZ header's bounds, then popup."""
        from ..formats import read_bounds, scan_file_problem

        paths = _selected_paths(self)
        meshes = [p for p in paths if p.lower().endswith(".ply") and scan_file_problem(p)]
        problems = [scan_file_problem(p) for p in paths if p not in meshes]
        problems = [m for m in problems if m]
        if meshes and hasattr(bpy.ops.wm, "ply_import"):
            directory = os.path.dirname(meshes[0])
            bpy.ops.wm.ply_import('INVOKE_DEFAULT', directory=directory,
                                  files=[{"name": os.path.basename(p)} for p in meshes])
            if len(meshes) == len(paths):
                return {'CANCELLED'}     # nothing left for ScanReel; Blender's importer has them
            self._keep_only([p for p in paths if p not in meshes])
        if problems:
            return cancelled(self, problems[0])
        if len(_selected_paths(self)) == 1:
            bounds = read_bounds(_selected_paths(self)[0], convert_units=self.convert_units)
            if bounds is not None:
                bounds = _turned_bounds(bounds, self.up_axis)
                if not self.properties.is_property_set("crop_min"):
                    self.crop_min = bounds[0]
                if not self.properties.is_property_set("crop_max"):
                    self.crop_max = bounds[1]
        return self.invoke_popup(context)

    def _keep_only(self, paths):
        self.files.clear()
        for path in paths:
            self.files.add().name = os.path.basename(path)

    def _copy_scene_settings(self, context):
        settings = getattr(getattr(context.scene, "scanreel", None), "imports", None)
        if settings is None:
            return
        for key in IMPORT_OPTION_NAMES:
            if self.properties.is_property_set(key):
                continue
            if key in ("crop_min", "crop_max") and not settings.is_property_set(key):
                continue             # an unset corner stays the scan's own
            setattr(self, key, getattr(settings, key))

    def execute(self, context):
        from ..formats import read

        if self.use_scene_settings:
            self._copy_scene_settings(context)
        paths = _selected_paths(self)
        if not paths:
            return cancelled(self, rpt_("No file selected"))
        progress = _Progress(context, 2 * len(paths))
        scan_sets = []
        try:
            # Read everything first: a bad file cancels before anything is created.
            for k, path in enumerate(paths):
                scan_sets.append(read(path, progress=progress.within(k), **read_options(self, path)))
                if scan_sets[-1].n_points == 0:
                    raise ValueError(rpt_("{:s}: the file holds no points; nothing was "
                                          "imported").format(path))
                if self.register_method != 'NONE' and len(scan_sets[-1].scans) > 1:
                    try:
                        scan_sets[-1], _ = register_scan_set(scan_sets[-1], self.register_method,
                                                             self.marker_radius, self.write_report)
                    except ValueError as exc:   # import as the file says, and say why
                        self.report({'WARNING'}, rpt_("{:s}: not registered: {:s}").format(
                            os.path.basename(path), str(exc)))
                progress.update(k + 1)
            scene = context.scene
            everything = np.concatenate([s.positions for s in scan_sets]) if len(scan_sets) > 1 \
                else scan_sets[0].positions
            offset = choose_offset(scene, everything)
            del everything
            collection = context.collection or scene.collection
            built = []
            with DataTransaction() as tx:
                for k, (path, scan_set) in enumerate(zip(paths, scan_sets)):
                    name = os.path.splitext(os.path.basename(path))[0]
                    built.append(build_scan_objects(
                        scan_set, name, tx, offset=offset, per_station=self.per_station,
                        as_points=self.as_points, point_radius=self.point_radius or None))
                    progress.update(len(paths) + k + 1)
                for root, objects in built:
                    _link(root, objects, collection)
        except ValueError as exc:
            return cancelled(self, exc)
        finally:
            progress.end()
        scan_objects.set_offset(scene, offset)
        for obj in context.view_layer.objects:
            obj.select_set(False)
        for root, objects in built:
            for obj in objects:
                obj.select_set(True)
        context.view_layer.objects.active = built[-1][1][0]
        n_points = sum(s.n_points for s in scan_sets)
        n_objects = sum(len(objects) for _, objects in built)
        # readers note what they had to decide for the user (e.g. a stale LAS point count)
        for scan_set in scan_sets:
            for warning in (scan_set.metadata or {}).get("warnings", ()):
                self.report({'WARNING'}, warning)
        # Reports go through rpt_ as templates (Blender's operators do the same), so a
        # translation sees one message whatever the numbers.
        return finished(self, rpt_("Imported {:,d} points into {:d} object(s) from {:d} "
                                   "file(s)").format(n_points, n_objects, len(paths)))


def _export_mesh_objects(context):
    objects = [o for o in context.selected_objects if o.type == 'MESH']
    if not objects and context.active_object is not None and context.active_object.type == 'MESH':
        objects = [context.active_object]
    return objects


class EXPORT_SCENE_OT_scanreel_points(bpy.types.Operator, ExportHelper):
    """Export the selected point objects as binary PLY or PTS, in their original coordinates"""

    bl_idname = "export_scene.scanreel_points"
    bl_label = "Export Laser Scan"
    bl_options = {'REGISTER', 'PRESET'}

    filename_ext = ".ply"
    filter_glob: StringProperty(default="*.ply;*.pts", options={'HIDDEN'}, maxlen=255)
    file_format: EnumProperty(
        name="Format", default='PLY', description="File format to write",
        items=(('PLY', "Binary PLY", "Binary little-endian PLY with double coordinates"),
               ('PTS', "PTS", "Leica PTS ASCII: x y z intensity r g b")))

    @classmethod
    def poll(cls, context):
        if not _export_mesh_objects(context):
            cls.poll_message_set("No selected or active mesh object to export")
            return False
        return True

    def check(self, context):
        # Keep the extension in step with the chosen format.
        ext = "." + self.file_format.lower()
        if self.filepath and not self.filepath.lower().endswith(ext):
            self.filepath = os.path.splitext(self.filepath)[0] + ext
            return True
        return False

    def execute(self, context):
        from ..formats import write

        path = self.filepath
        ext = os.path.splitext(path)[1].lower()
        if ext not in (".ply", ".pts"):
            path = os.path.splitext(path)[0] + "." + self.file_format.lower()
        try:
            scan_set = scan_set_from_objects(_export_mesh_objects(context))
            scale = scan_set.metadata.get("unit_scale")
            if path.lower().endswith(".ply") and scale is not None:
                # Back to the units its coordinate system (written in the header) names.
                scan_set.positions /= np.asarray(scale, np.float64)
            write(path, scan_set)
        except (ValueError, OSError) as exc:
            return cancelled(self, exc)
        if path.lower().endswith(".pts") and scan_set.metadata.get("crs_wkt"):
            self.report({'WARNING'}, rpt_("PTS has no place for a coordinate system: written in "
                                          "metres without it (export PLY to keep it)"))
        return finished(self, rpt_("Wrote {:,d} points to {:s}").format(scan_set.n_points, path))


class IMPORT_SCENE_FH_scanreel_points(bpy.types.FileHandler):
    """Drop laser scan files on the 3D viewport or the Outliner to import them"""

    bl_idname = "IMPORT_SCENE_FH_scanreel_points"
    bl_label = "Laser Scan"
    bl_import_operator = "import_scene.scanreel_points"
    bl_file_extensions = ";".join(EXTENSIONS)

    @classmethod
    def poll_drop(cls, context):
        # Blender's importers' rule: the 3D viewport, or the Outliner showing the view layer.
        # The dropped paths are not in the context: .ply/.txt/.csv are sniffed in invoke.
        return poll_file_object_drop(context)


def _draw_options(layout, settings):
    col = layout.column(heading="Units")
    col.prop(settings, "convert_units")
    layout.prop(settings, "up_axis")
    col = layout.column(heading="Objects")
    col.prop(settings, "per_station")
    col.prop(settings, "as_points")
    sub = col.column()
    sub.active = settings.as_points
    sub.prop(settings, "point_radius")
    col = layout.column()
    col.prop(settings, "subsample")
    if settings.subsample == 'EVERY_NTH':
        col.prop(settings, "every_nth")
    elif settings.subsample == 'RANDOM':
        col.prop(settings, "random_fraction")
        col.prop(settings, "seed")
    elif settings.subsample == 'VOXEL':
        col.prop(settings, "voxel_size")
    col.prop(settings, "max_range")
    col.prop(settings, "use_crop")
    if settings.use_crop:
        col.prop(settings, "crop_min")
        col.prop(settings, "crop_max")
    col = layout.column(heading="Stations")
    col.prop(settings, "register_method")
    sub = col.column()
    sub.active = settings.register_method != 'NONE'
    sub.prop(settings, "marker_radius")
    sub.prop(settings, "write_report")


class VIEW3D_PT_scanreel_import(ScanReelSubPanelMixin, bpy.types.Panel):
    bl_label = "Import"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.scanreel.imports
        _draw_options(layout, settings)
        row = layout.row()
        op = row.operator("import_scene.scanreel_points", text="Import Laser Scan", icon='IMPORT')
        op.use_scene_settings = True
        obj = context.active_object
        if obj is not None and obj.type == 'MESH':
            layout.operator("export_scene.scanreel_points", text="Export Points", icon='EXPORT')
        # Register Stations with the panel's method and radius (None: the operator's default).
        op = layout.operator("object.scanreel_register_stations", icon='SNAP_ON')
        if settings.register_method != 'NONE':
            op.register_method = settings.register_method
        op.marker_radius = settings.marker_radius
        op.write_report = settings.write_report


def menu_import(self, context):
    self.layout.operator(IMPORT_SCENE_OT_scanreel_points.bl_idname,
                         text="Laser Scan (.pts .ptx .e57 .ply .las .laz .xyz)")


def menu_export(self, context):
    self.layout.operator(EXPORT_SCENE_OT_scanreel_points.bl_idname, text="Laser Scan (.ply .pts)")


classes = (ImportSettings, IMPORT_SCENE_OT_scanreel_points, EXPORT_SCENE_OT_scanreel_points,
           IMPORT_SCENE_FH_scanreel_points, VIEW3D_PT_scanreel_import)


def register_hooks():
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister_hooks():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
