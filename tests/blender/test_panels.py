"""Draw every ScanReel panel with a recording fake layout in a few typical contexts.

A real UILayout cannot be built headless, so ``draw()`` runs against :class:`LayoutRecorder`, which
records every call; a draw that touches a missing property raises, because ``prop`` calls are checked
against the real RNA of the data they name.
"""

import types

import numpy as np
import pytest

pytestmark = pytest.mark.smoke


class LayoutRecorder:
    """Stands in for bpy.types.UILayout: records calls and checks that props exist."""

    CONTAINERS = {"row", "column", "box", "split", "grid_flow", "column_flow", "panel"}

    def __init__(self, calls=None, kind="layout"):
        self.calls = [] if calls is None else calls
        self.kind = kind
        self.use_property_split = False
        self.use_property_decorate = True
        self.enabled = True
        self.active = True
        self.alert = False
        self.scale_y = 1.0

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.calls.append((self.kind, name, args, kwargs))
            if name == "prop":
                data, prop_name = args[0], args[1]
                assert prop_name in data.bl_rna.properties, f"{prop_name} not on {data}"
            if name in self.CONTAINERS:
                return LayoutRecorder(self.calls, name)
            if name == "panel_prop" or name == "panel":
                return (LayoutRecorder(self.calls, "header"), LayoutRecorder(self.calls, "body"))
            return types.SimpleNamespace(filepath="", directory="", files=[])
        return call


def scanreel_panels(bpy):
    return [cls for cls in bpy.types.Panel.__subclasses__()
            if getattr(cls, "bl_category", None) == "ScanReel" and cls.is_registered]


def draw_all(bpy):
    """Draw each panel whose poll passes; return {panel name: recorded calls}."""
    drawn = {}
    for panel in scanreel_panels(bpy):
        if hasattr(panel, "poll") and not panel.poll(bpy.context):
            continue
        recorder = LayoutRecorder()
        fake = types.SimpleNamespace(layout=recorder, bl_label=panel.bl_label)
        panel.draw(fake, bpy.context)
        drawn[panel.__name__] = recorder.calls
    return drawn


def add_scan_object(bpy):
    from addon.blender import mesh_bridge
    mesh = mesh_bridge.new_mesh("scan", np.random.default_rng(0).random((50, 3)))
    obj = mesh_bridge.new_object("scan", mesh)
    obj["scanreel_offset"] = (1.0, 2.0, 3.0)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def test_all_five_panels_exist(blender):
    names = {p.__name__ for p in scanreel_panels(blender)}
    assert {"VIEW3D_PT_scanreel", "VIEW3D_PT_scanreel_import", "VIEW3D_PT_scanreel_mesh",
            "VIEW3D_PT_scanreel_simplify", "VIEW3D_PT_scanreel_film"} <= names


def test_panels_draw_with_nothing_selected(clean_scene):
    drawn = draw_all(clean_scene)
    assert "VIEW3D_PT_scanreel" in drawn
    assert any(c[1] == "label" and "No active object" in c[3].get("text", "")
               for c in drawn["VIEW3D_PT_scanreel"])
    assert "VIEW3D_PT_scanreel_import" in drawn  # importing needs no selection


def test_panels_draw_with_a_scan_object(clean_scene):
    add_scan_object(clean_scene)
    drawn = draw_all(clean_scene)
    for name in ("VIEW3D_PT_scanreel", "VIEW3D_PT_scanreel_import", "VIEW3D_PT_scanreel_mesh",
                 "VIEW3D_PT_scanreel_simplify", "VIEW3D_PT_scanreel_film"):
        assert name in drawn, name
        assert drawn[name], f"{name} drew nothing"
    assert any("Offset" in c[3].get("text", "") for c in drawn["VIEW3D_PT_scanreel"])


def test_panel_operators_are_registered(clean_scene):
    """Every operator a panel offers must exist, or the button would be dead."""
    add_scan_object(clean_scene)
    for calls in draw_all(clean_scene).values():
        for kind, name, args, kwargs in calls:
            if name == "operator":
                category, op = args[0].split(".")
                assert hasattr(getattr(clean_scene.ops, category), op), args[0]
                idname = f"{category.upper()}_OT_{op}"
                assert hasattr(clean_scene.types, idname), idname


@pytest.mark.parametrize("op_path", ["object.scanreel_triangulate", "object.scanreel_simplify"])
def test_mesh_operators_refuse_without_an_active_object(clean_scene, op_path):
    category, name = op_path.split(".")
    op = getattr(getattr(clean_scene.ops, category), name)
    assert not op.poll()
    with pytest.raises(RuntimeError, match="(?i)active"):
        op()
