"""Everything the add-on registers exists by name, and unregistering removes all of it."""

import importlib

import pytest

pytestmark = pytest.mark.smoke

OPERATORS = [
    "IMPORT_SCENE_OT_scanreel_points",
    "EXPORT_SCENE_OT_scanreel_points",
    "OBJECT_OT_scanreel_triangulate",
    "OBJECT_OT_scanreel_simplify",
    "OBJECT_OT_scanreel_camera_path_load",
    "OBJECT_OT_scanreel_camera_path_export",
    "RENDER_OT_scanreel_film_setup",
    "RENDER_OT_scanreel_film_render",
    "OBJECT_OT_scanreel_register_stations",
    "IMPORT_SCENE_FH_scanreel_points",
]
PANELS = [
    "VIEW3D_PT_scanreel",
    "VIEW3D_PT_scanreel_import",
    "VIEW3D_PT_scanreel_mesh",
    "VIEW3D_PT_scanreel_simplify",
    "VIEW3D_PT_scanreel_film",
]


def test_operators_panels_and_settings_exist(blender):
    for name in OPERATORS + PANELS:
        assert hasattr(blender.types, name), name
    scene = blender.context.scene
    for group in ("imports", "mesh", "simplify", "film"):
        assert getattr(scene.scanreel, group) is not None, group


def test_sub_panels_sit_in_the_scanreel_tab(blender):
    for name in PANELS:
        panel = getattr(blender.types, name)
        assert panel.bl_space_type == 'VIEW_3D' and panel.bl_region_type == 'UI'
        assert panel.bl_category == "ScanReel"
        if name != "VIEW3D_PT_scanreel":
            assert panel.bl_parent_id == "VIEW3D_PT_scanreel"


def test_every_module_class_is_registered(blender):
    from addon.blender import MODULES
    for module in MODULES:
        for cls in module.classes:
            assert cls.is_registered, cls.__name__


def test_unregister_then_register_again_is_clean(blender):
    import addon
    addon.unregister()
    try:
        for name in OPERATORS + PANELS:
            assert not hasattr(blender.types, name), name
        assert not hasattr(blender.types.Scene, "scanreel")
    finally:
        addon.register()
    assert hasattr(blender.types.Scene, "scanreel")


def test_addon_module_does_not_import_bpy_at_import_time():
    """Enabling stays cheap and the root package loads in plain Python (pytest collects it)."""
    mod = importlib.import_module("addon")
    assert "bpy" not in vars(mod)
