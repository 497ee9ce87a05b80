"""Simplify sub-panel of the ScanReel sidebar: settings and the edge-collapse operator.

The operator reads the active mesh as arrays, runs :mod:`addon.core.simplify` and swaps in a new
mesh datablock built from the result, carrying every point attribute (``Col``, ``intensity``,
...) and every vertex group's weights through ``birth_vertex``; the vertices of a *Lock Group*
neither move nor go. Nothing is changed until the result is complete, so an error or
a cancel leaves the mesh as it was; the swap is one undo step. Run from the UI it is modal: a
timer runs the core in short steps, shows progress in the status bar and stops on Esc. On first
use after an install numba has not compiled the core's kernels yet (about a minute): the modal
run then first compiles them in a thread (:mod:`addon.core.warmup`) while the timer only updates
the status bar, so Blender stays responsive and Esc works. In background mode (scripts, tests)
``invoke`` is never called and ``execute`` runs it at once, compiling in the foreground.
"""

import time

import bpy
from bpy.app.translations import pgettext_rpt as rpt_
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from .ops_common import begin_modal, cancelled, end_modal, poll_active_mesh, set_status
from .panels import ScanReelSubPanelMixin, settings_operator, split_layout

METHOD_ITEMS = (
    ('QUADRIC', "Quadric", "Garland-Heckbert quadric error with optimal placement and color "
     "weighting: best quality"),
    ('MELAX', "Melax", "Edge length times curvature (Melax 1998), collapsing onto an endpoint"),
    ('RANDOM', "Random", "Random vertex into a random neighbour, the seed paper's method: fastest, "
     "poorest"),
)
TARGET_ITEMS = (
    ('RATIO', "Ratio", "Keep a fraction of the faces"),
    ('COUNT', "Count", "Keep a number of faces"),
    ('ERROR', "Error Only", "Simplify as far as the maximum error allows"),
)

#: a vertex of the Lock Group with at least this weight neither moves nor goes
LOCK_WEIGHT = 0.5
#: seconds of work per timer tick: short enough for the UI to stay responsive
TICK_SECONDS = 0.1
#: status bar text while the warm-up thread compiles the kernels (first use after install)
PREPARING_TEXT = "Preparing the simplifier: compiling on first use, about a minute (Esc to cancel)"


class WarmUpFailed(Exception):
    """The warm-up thread raised: the kernels could not be compiled."""


def _options(owner):
    """Plain keyword arguments for the core from settings or operator properties."""
    kwargs = {"method": owner.method.lower(), "keep_boundary": owner.keep_boundary,
              "close_holes": owner.close_holes, "seed": owner.seed}
    if owner.target_mode == 'RATIO':
        kwargs["target_ratio"] = owner.target_ratio
    elif owner.target_mode == 'COUNT':
        kwargs["target_count"] = owner.target_count
    if owner.use_max_error or owner.target_mode == 'ERROR':
        kwargs["max_error"] = owner.max_error
    if owner.use_colors:
        kwargs["color_weight"] = owner.color_weight
    return kwargs


class _SimplifyProps:
    """Properties shared by the scene settings and the operator (same names)."""

    method: EnumProperty(name="Method", description="How the edges to collapse are chosen",
                         items=METHOD_ITEMS, default='QUADRIC')
    target_mode: EnumProperty(name="Target", description="What decides when to stop",
                              items=TARGET_ITEMS, default='RATIO')
    target_ratio: FloatProperty(name="Ratio", description="Fraction of the faces to keep",
                                default=0.1, min=0.0, max=1.0, soft_min=0.001, subtype='FACTOR')
    target_count: IntProperty(name="Faces", description="Number of faces to keep",
                              default=100_000, min=0, soft_max=10_000_000)
    use_max_error: BoolProperty(name="Limit Error", description="Never collapse an edge whose "
                                "error exceeds the maximum error", default=False)
    max_error: FloatProperty(name="Max Error", description="Largest quadric error a collapse may "
                             "make (distance to the original surface, object units)",
                             default=0.001, min=0.0, soft_max=1.0, precision=5,
                             subtype='DISTANCE', unit='LENGTH')
    keep_boundary: BoolProperty(name="Keep Boundary", description="Keep open borders in place so "
                                "holes neither grow nor close", default=True)
    close_holes: IntProperty(name="Close Holes", description="Before simplifying, close holes "
                             "with at most this many border edges (scanner dropouts: scans are "
                             "judged with dropouts filled); 0 keeps every hole", default=24,
                             min=0, soft_max=64)
    use_colors: BoolProperty(name="Weigh Colors", description="Avoid collapsing across color "
                             "changes of the Col attribute (quadric only)", default=True)
    color_weight: FloatProperty(name="Color Weight", description="Cost of a full color change, "
                                "in units of the object size", default=1.0, min=0.0,
                                soft_max=10.0)
    seed: IntProperty(name="Seed", description="Random seed of the random method", default=0,
                      min=0)
    lock_group: StringProperty(name="Lock Group", description="Vertex group whose vertices "
                               f"(weight {LOCK_WEIGHT} or more) neither move nor go; empty locks "
                               "nothing", default="")


class SimplifySettings(_SimplifyProps, bpy.types.PropertyGroup):
    __slots__ = ()


def _read_mesh(obj):
    """Arrays of the object's mesh: positions, triangles, was_triangulated, point attributes."""
    from .mesh_bridge import mesh_positions, mesh_triangles
    from .scan_objects import read_point_attributes

    mesh = obj.data
    if len(mesh.vertices) == 0:
        raise ValueError(f"{obj.name}: the mesh is empty, it has no faces to simplify")
    positions = mesh_positions(mesh)
    triangles, triangulated = mesh_triangles(mesh)
    if len(triangles) == 0:
        # the core says so too, but only once the kernels are warm: a selected point cloud
        # must not wait a minute for this on first use
        raise ValueError(f"{obj.name}: the mesh has no faces to simplify")
    return positions, triangles, triangulated, read_point_attributes(mesh)


def _read_vertex_groups(obj):
    """Weights of every vertex group of ``obj``: ``{name: (n,) float32}``, -1 where a vertex is
    not in the group, in the groups' order. Blender has no bulk access to them, so this loops
    over the vertices in Python (about a second per million vertices), and only when the
    object has groups."""
    groups = list(obj.vertex_groups)
    if not groups:
        return {}
    weights = np.full((len(groups), len(obj.data.vertices)), -1.0, np.float32)
    row = {group.index: i for i, group in enumerate(groups)}
    for vertex in obj.data.vertices:
        for element in vertex.groups:
            i = row.get(element.group)
            if i is not None:
                weights[i, vertex.index] = element.weight
    return {group.name: weights[i] for i, group in enumerate(groups)}


def _write_vertex_groups(obj, weights, birth, active_index, locked_names):
    """Give the new mesh of ``obj`` the groups and weights of ``_read_vertex_groups`` through
    ``birth`` (one ``add`` call per distinct weight). The group names live on the mesh since
    Blender 3.0, so the new mesh starts without any."""
    for name, values in weights.items():
        group = obj.vertex_groups.get(name) or obj.vertex_groups.new(name=name)
        group.lock_weight = name in locked_names
        values = values[birth]
        members = np.flatnonzero(values >= 0.0)
        distinct, which = np.unique(values[members], return_inverse=True)
        order = np.argsort(which, kind="stable")
        bounds = np.searchsorted(which[order], np.arange(len(distinct) + 1))
        for k, weight in enumerate(distinct):
            group.add(members[order[bounds[k]:bounds[k + 1]]].tolist(), float(weight), 'REPLACE')
    if weights:
        obj.vertex_groups.active_index = active_index


def _read(op, context):
    """Read the active mesh into plain arrays on ``op`` (raises ValueError on an empty mesh)."""
    obj = context.active_object
    positions, triangles, triangulated, attributes = _read_mesh(obj)
    op._object_name = obj.name
    op._positions = positions
    op._triangles = triangles
    op._attributes = attributes
    op._triangulated = triangulated
    op._n_before = len(triangles)
    op._vertex_groups = _read_vertex_groups(obj)
    op._active_group = obj.vertex_groups.active_index
    op._locked_groups = {group.name for group in obj.vertex_groups if group.lock_weight}
    op._locked = None
    if op.lock_group:
        weights = op._vertex_groups.get(op.lock_group)
        if weights is None:
            raise ValueError(f"{obj.name}: no vertex group named {op.lock_group!r} to lock")
        op._locked = weights >= LOCK_WEIGHT


def _build(op):
    """Build the resumable core job from the arrays :func:`_read` stored (raises ValueError on
    bad input or options). Runs numba kernels: compiles them when they are not warm."""
    from ..core.simplify import Simplifier
    from .mesh_bridge import COLOR_ATTRIBUTE

    kwargs = _options(op)
    colors = op._attributes.get(COLOR_ATTRIBUTE)
    weigh = {"colors": colors} if colors is not None and "color_weight" in kwargs else None
    op._simplifier = Simplifier(op._positions, op._triangles, attributes=weigh,
                                locked=op._locked, what=op._object_name, **kwargs)
    op._positions = op._triangles = None  # the simplifier holds its own copies
    op._started = time.perf_counter()


def _prepare(op, context):
    """Read the mesh and build the resumable core job on ``op`` (raises ValueError)."""
    _read(op, context)
    _build(op)


def _start(op, context):
    """Start of the modal run: the mesh is read at once (so an empty one fails now); the core
    job is built now if the kernels are compiled, or else after the warm-up thread this starts.

    Building the job before the warm-up would compile most kernels on the main thread, the
    very freeze the warm-up avoids, so bad options on a cold start are reported once it is done.
    """
    from ..core import warmup
    from ..core.simplify import DEFAULT_OPTIONS

    _read(op, context)
    op._simplifier = None
    op._warm_up = None
    # only the method in use, and the pass path only for a mesh that may take it (closing
    # holes adds faces, hence the margin): all three methods cost a third more compile time
    method = op.method.lower()
    passes = method != "random" and 2 * op._n_before > DEFAULT_OPTIONS.pass_switch_faces
    if warmup.is_warm([method], passes=passes):
        _build(op)
    else:
        op._warm_up = warmup.start_warm_up([method], passes=passes)


def _apply(op, context):
    """Swap the simplified mesh into the object (one datablock, materials kept)."""
    from .mesh_bridge import DataTransaction, new_mesh

    obj = bpy.data.objects[op._object_name]
    positions, triangles, birth = op._simplifier.result()
    old = obj.data
    with DataTransaction() as tx:
        attributes = {name: values[birth] for name, values in op._attributes.items()}
        mesh = tx.add(new_mesh(old.name, positions, triangles, attributes))
        for material in old.materials:
            mesh.materials.append(material)
        for key in old.keys():
            mesh[key] = old[key]
        obj.data = mesh
        try:
            _write_vertex_groups(obj, op._vertex_groups, birth, op._active_group,
                                 op._locked_groups)
        except Exception:
            obj.data = old  # before the transaction removes the new mesh
            raise
    name = old.name
    if old.users == 0:
        bpy.data.meshes.remove(old)  # no orphan left behind; Undo restores it
        mesh.name = name
    seconds = time.perf_counter() - op._started
    dropped = op._simplifier.n_dropped
    note = rpt_(" ({:d} degenerate faces dropped)").format(dropped) if dropped else ""
    closed = op._simplifier.n_closed
    if closed:
        note += rpt_(" ({:d} holes closed)").format(closed)
    # specks too small for a face of the result (far fragments, seat edges seen through gaps):
    # they leave the mesh, and a user who sees fewer islands should read why
    parts = op._simplifier.n_parts_dropped
    if parts:
        note += rpt_(" ({:d} small parts dropped)").format(parts)
    if op._triangulated:
        note += rpt_(" (polygons were triangulated first)")
    op.report({'INFO'}, rpt_("{:s}: {:,d} -> {:,d} faces in {:.2f} s{:s}").format(
        obj.name, op._n_before, len(triangles), seconds, note))


def _tick(op, context):
    """One timer step of the modal run: work for about TICK_SECONDS, show progress."""
    job = op._simplifier
    stop = time.perf_counter() + TICK_SECONDS
    job.step(20_000)
    while not job.done and time.perf_counter() < stop:
        job.step(20_000)
    context.window_manager.progress_update(job.fraction)
    set_status(context, f"Simplifying {op._object_name}: {100 * job.fraction:.0f} %, "
                     f"{job.n_faces:,} faces (Esc to cancel)")
    return job.done


def _wait_for_warm_up(op, context):
    """One timer step while the kernels compile: True once the job could be built.

    Only polls the thread and updates the status bar, so the UI stays responsive. Raises
    ValueError from :func:`_build` on bad input, and :class:`WarmUpFailed` when the warm-up
    raised.
    """
    job = op._warm_up
    if not job.done:
        set_status(context, PREPARING_TEXT)
        return False
    if job.failed:
        raise WarmUpFailed(f"{op._object_name}: the simplifier could not be prepared "
                           f"({type(job.error).__name__}: {job.error})")
    op._warm_up = None
    _build(op)
    return True


class OBJECT_OT_scanreel_simplify(_SimplifyProps, bpy.types.Operator):
    """Reduce the faces of the active mesh by edge collapse, keeping its colors and attributes"""

    bl_idname = "object.scanreel_simplify"
    bl_label = "Simplify Mesh"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return poll_active_mesh(cls, context)

    def execute(self, context):
        from ..core.simplify import SimplifyCancelled

        try:
            _prepare(self, context)
            job = self._simplifier
            wm = context.window_manager
            wm.progress_begin(0.0, 1.0)
            try:
                while not job.step():
                    wm.progress_update(job.fraction)
            finally:
                wm.progress_end()
            _apply(self, context)
        except (ValueError, SimplifyCancelled) as exc:
            return cancelled(self, exc)
        return {'FINISHED'}

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            _start(self, context)
        except ValueError as exc:
            return cancelled(self, exc)
        return begin_modal(self, context, 0.01)

    def modal(self, context, event):
        if event.type in {'ESC', 'RIGHTMOUSE'}:
            # a warm-up still running is left to finish in its thread (it only compiles, and
            # the next run picks it up); the mesh has not been touched yet in any case
            end_modal(self, context)
            self.report({'WARNING'}, rpt_("{:s}: simplification cancelled, mesh unchanged")
                        .format(self._object_name))
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        try:
            if getattr(self, "_simplifier", None) is None and not _wait_for_warm_up(self, context):
                return {'RUNNING_MODAL'}
            if not _tick(self, context):
                return {'RUNNING_MODAL'}
            end_modal(self, context)
            _apply(self, context)
        except (ValueError, WarmUpFailed) as exc:
            end_modal(self, context)
            return cancelled(self, exc)
        return {'FINISHED'}


class VIEW3D_PT_scanreel_simplify(ScanReelSubPanelMixin, bpy.types.Panel):
    bl_label = "Simplify"

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.scanreel.simplify
        layout.prop(settings, "method")
        layout.prop(settings, "target_mode")
        if settings.target_mode == 'RATIO':
            layout.prop(settings, "target_ratio")
        elif settings.target_mode == 'COUNT':
            layout.prop(settings, "target_count")
        if settings.target_mode != 'ERROR':
            layout.prop(settings, "use_max_error")
        col = layout.column()
        col.active = settings.use_max_error or settings.target_mode == 'ERROR'
        col.prop(settings, "max_error")
        layout.prop(settings, "keep_boundary")
        layout.prop(settings, "close_holes")
        obj = context.active_object
        if obj is not None and obj.type == 'MESH':
            layout.prop_search(settings, "lock_group", obj, "vertex_groups")
        if settings.method == 'QUADRIC':
            layout.prop(settings, "use_colors")
            col = layout.column()
            col.active = settings.use_colors
            col.prop(settings, "color_weight")
        elif settings.method == 'RANDOM':
            layout.prop(settings, "seed")
        settings_operator(layout, OBJECT_OT_scanreel_simplify.bl_idname, settings, _SimplifyProps.__annotations__,
                          icon='MOD_DECIM')


classes = (SimplifySettings, OBJECT_OT_scanreel_simplify, VIEW3D_PT_scanreel_simplify)
