"""Film sub-panel of the ScanReel sidebar, its settings and operators (filled by the Film issue)."""

import bpy

from .panels import ScanReelPanelMixin


class FilmSettings(bpy.types.PropertyGroup):
    __slots__ = ()


class VIEW3D_PT_scanreel_film(ScanReelPanelMixin, bpy.types.Panel):
    bl_label = "Film"
    bl_parent_id = "VIEW3D_PT_scanreel"

    def draw(self, context):
        self.layout.label(text="Film")


classes = (FilmSettings, VIEW3D_PT_scanreel_film)
