"""Simplify sub-panel of the ScanReel sidebar, its settings and operators (filled by the Simplify issue)."""

import bpy

from .panels import ScanReelPanelMixin


class SimplifySettings(bpy.types.PropertyGroup):
    __slots__ = ()


class VIEW3D_PT_scanreel_simplify(ScanReelPanelMixin, bpy.types.Panel):
    bl_label = "Simplify"
    bl_parent_id = "VIEW3D_PT_scanreel"

    def draw(self, context):
        self.layout.label(text="Simplify")


classes = (SimplifySettings, VIEW3D_PT_scanreel_simplify)
