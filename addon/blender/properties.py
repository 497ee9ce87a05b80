"""Scene settings of ScanReel: ``scene.scanreel`` groups one PropertyGroup per sidebar panel.

The feature groups are defined beside their operators; this module only bundles them so the
whole configuration lives (and is saved) with the scene.
"""

import bpy
from bpy.props import PointerProperty

from .ops_film import FilmSettings
from .ops_import import ImportSettings
from .ops_mesh import MeshSettings
from .ops_simplify import SimplifySettings


class ScanSettings(bpy.types.PropertyGroup):
    __slots__ = ()

    imports: PointerProperty(type=ImportSettings, name="Import", description="Scan import options")
    mesh: PointerProperty(type=MeshSettings, name="Mesh", description="Triangulation options")
    simplify: PointerProperty(type=SimplifySettings, name="Simplify", description="Simplification options")
    film: PointerProperty(type=FilmSettings, name="Film", description="Flythrough rendering options")


classes = (ScanSettings,)


def register_hooks():
    bpy.types.Scene.scanreel = PointerProperty(type=ScanSettings, name="ScanReel",
                                               description="ScanReel settings of this scene")


def unregister_hooks():
    if hasattr(bpy.types.Scene, "scanreel"):
        del bpy.types.Scene.scanreel
