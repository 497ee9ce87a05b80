"""The "ScanReel" tab of the 3D viewport sidebar: the parent panel and what its sub-panels share.

The sub-panels (Import, Mesh, Simplify, Film) live beside their operators in ``ops_*.py``;
``draw()`` methods only lay out properties and operators, they never compute.
"""

import bpy
from bpy.app.translations import pgettext_iface as iface_

from .scan_objects import get_offset


class ScanReelPanelMixin:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "ScanReel"


class ScanReelSubPanelMixin(ScanReelPanelMixin):
    """The feature sub-panels (Import, Mesh, Simplify, Film) sit inside the ScanReel panel."""

    bl_parent_id = "VIEW3D_PT_scanreel"


def split_layout(layout):
    """A sub-panel's layout: labels left of their fields, no animation decorators."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


def settings_operator(layout, idname: str, settings, names, **kwargs):
    """A button for operator ``idname`` that runs with the panel's ``settings`` (the properties
    ``names``, which the operator and the settings group share)."""
    op = layout.operator(idname, **kwargs)
    for name in names:
        setattr(op, name, getattr(settings, name))
    return op


class VIEW3D_PT_scanreel(ScanReelPanelMixin, bpy.types.Panel):
    """Laser scan to film: import, mesh, simplify and render"""

    bl_label = "ScanReel"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None:
            layout.label(text="No active object", icon='INFO')
            return
        offset = get_offset(obj)
        layout.label(text=obj.name, translate=False,
                     icon='OUTLINER_OB_POINTCLOUD' if obj.type == 'POINTCLOUD'
                     else 'OUTLINER_OB_MESH' if obj.type == 'MESH' else 'OBJECT_DATA')
        if offset is not None:
            # Translated as a template, as Blender's own panels do; the numbers are filled in after.
            layout.label(text=iface_("Offset: {:.3f}, {:.3f}, {:.3f}").format(*offset),
                         translate=False)


classes = (VIEW3D_PT_scanreel,)
