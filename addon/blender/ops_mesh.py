"""Mesh sub-panel of the ScanReel sidebar, its settings and operators (filled by the Mesh issue)."""

import bpy

from .panels import ScanReelPanelMixin


class MeshSettings(bpy.types.PropertyGroup):
    __slots__ = ()


class VIEW3D_PT_scanreel_mesh(ScanReelPanelMixin, bpy.types.Panel):
    bl_label = "Mesh"
    bl_parent_id = "VIEW3D_PT_scanreel"

    def draw(self, context):
        self.layout.label(text="Mesh")


classes = (MeshSettings, VIEW3D_PT_scanreel_mesh)
