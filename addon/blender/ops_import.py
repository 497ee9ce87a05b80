"""Import sub-panel of the ScanReel sidebar, its settings and operators (filled by the Import issue)."""

import bpy

from .panels import ScanReelPanelMixin


class ImportSettings(bpy.types.PropertyGroup):
    __slots__ = ()


class VIEW3D_PT_scanreel_import(ScanReelPanelMixin, bpy.types.Panel):
    bl_label = "Import"
    bl_parent_id = "VIEW3D_PT_scanreel"

    def draw(self, context):
        self.layout.label(text="Import")


classes = (ImportSettings, VIEW3D_PT_scanreel_import)
