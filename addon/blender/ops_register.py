"""Register Stations: place scan stations that arrived without poses, from targets and ICP.

``object.scanreel_register_stations`` collects the selected scan stations (the active one is the
reference, the others follow by name) through :func:`.scan_objects.scan_set_from_objects`, runs
:func:`addon.core.register.register_stations` and moves each station object by its correction,
a world-matrix change only (vertices untouched), so Undo gives the previous poses back and the
object's previous world matrix is also kept in ``scanreel_pose_previous``. The residual report is
printed to the console and, when asked, written as JSON beside the scan file. A failure reports
what was found and changes nothing.

:func:`registration_properties` are the options the operator, the scene's import settings and
the importer share; :func:`register_scan_set` is the importer's entry.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty
from mathutils import Matrix

from . import scan_objects
from .ops_common import cancelled, finished

PREVIOUS_POSE = "scanreel_pose_previous"

METHOD_ITEMS = (
    ('MARKERS_ICP', "Markers then ICP", "Sphere targets give the start, point-to-plane ICP refines "
                                        "(a coarse search where fewer than 3 targets match)"),
    ('MARKERS', "Markers", "Sphere targets only: every station must share 3 targets, not on a line"),
    ('ICP', "ICP", "Point-to-plane ICP from the current poses (they must roughly overlap)"),
)
CORE_METHOD = {'MARKERS_ICP': "markers+icp", 'MARKERS': "markers", 'ICP': "icp"}


def registration_properties(with_none: bool = False) -> dict:
    """The registration options (one definition; ``with_none`` adds "don't register")."""
    items = ((('NONE', "None", "Keep the poses the file gives"),) if with_none else ()) + METHOD_ITEMS
    return {
        "register_method": EnumProperty(
            name="Register Stations", items=items, default='NONE' if with_none else 'MARKERS_ICP',
            description="How to place the stations relative to the first one"),
        "marker_radius": FloatProperty(
            name="Target Radius", default=0.2, min=0.001, soft_max=1.0, subtype='DISTANCE', unit='LENGTH',
            description="Radius of the sphere targets the stations see"),
        "write_report": BoolProperty(
            name="Write Report", default=False,
            description="Write the residual report as JSON beside the scan file "
                        "(<file>.registration.json)"),
    }


def register_scan_set(scan_set, method: str, marker_radius: float, write_report: bool = False):
    """Register a core ScanSet's stations (``method`` one of :data:`METHOD_ITEMS`' ids).

    Returns ``(registered scan set, report)``; raises the core's ValueError unchanged. Prints the
    report and, with ``write_report``, writes it beside ``scan_set.source``; returns the path
    written (or None) as the report's ``written`` attribute.
    """
    from ..core.register import register_stations, report_path

    registered, report = register_stations(scan_set, CORE_METHOD[method], marker_radius=marker_radius)
    print(report.format())
    report.written = None
    if write_report and scan_set.source and os.path.isdir(os.path.dirname(os.path.abspath(scan_set.source))):
        from ..formats.atomic import atomic_open

        path = report_path(scan_set.source)
        with atomic_open(path, "w", encoding="utf-8") as f:
            f.write(report.to_json())
        report.written = path
    return registered, report


def _stations(context):
    """Selected scan-station mesh objects, the active one first, then by name."""
    objects = [o for o in context.selected_objects if o.type == 'MESH' and scan_objects.POSE in o]
    active = context.active_object
    objects.sort(key=lambda o: (o is not active, o.name))
    return objects


class OBJECT_OT_scanreel_register_stations(bpy.types.Operator):
    """Place the selected scan stations relative to the active one, from sphere targets and ICP"""

    bl_idname = "object.scanreel_register_stations"
    bl_label = "Register Stations"
    bl_options = {'REGISTER', 'UNDO'}

    __annotations__ = {k: v for k, v in registration_properties().items()}

    @classmethod
    def poll(cls, context):
        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode first")
            return False
        if len(_stations(context)) < 2:
            cls.poll_message_set("Select two or more imported scan stations")
            return False
        return True

    def execute(self, context):
        objects = _stations(context)
        scan_set = scan_objects.scan_set_from_objects(objects, source=objects[0].get(scan_objects.SOURCE))
        before = [s.pose.copy() for s in scan_set.scans]
        try:
            registered, report = register_scan_set(scan_set, self.register_method, self.marker_radius,
                                                   self.write_report)
        except ValueError as exc:
            return cancelled(self, exc)
        for obj, old, scan in zip(objects, before, registered.scans):
            # correction in the common frame; Blender world = common - offset
            delta = scan.pose @ np.linalg.inv(old)
            offset = scan_objects.get_offset(obj, np.zeros(3))
            shift = np.eye(4)
            shift[:3, 3] = offset
            unshift = np.eye(4)
            unshift[:3, 3] = -offset
            matrix = np.array(obj.matrix_world, np.float64)
            obj[PREVIOUS_POSE] = [float(v) for v in matrix.ravel()]
            # a Matrix built from rows (a bare nested list is read as columns)
            obj.matrix_world = Matrix([list(map(float, row)) for row in unshift @ delta @ shift @ matrix])
        moved = max(s.change for s in report.stations[1:])
        text = (f"Registered {len(objects)} stations to {objects[0].name} ({report.method}); "
                f"largest move {moved[0]:.3f} m, {moved[1]:.3f} deg; report in the console")
        if report.written:
            text += f" and {report.written}"
        for note in report.notes:
            self.report({'WARNING'}, note)
        return finished(self, text)


classes = (OBJECT_OT_scanreel_register_stations,)
