"""Add-on preferences (cache folder, render device, threads), Blender's spelling and units in the
UI, and reports written for translation."""

import ast

import pytest

from conftest import ROOT


def test_preferences_registered_under_the_addon_and_used_by_the_film(clean_scene, monkeypatch, tmp_path):
    bpy = clean_scene
    from addon.blender import preferences
    from addon.blender.film.options import FilmOptions
    from addon.blender.film.render_settings import configure_render
    cls = preferences.SCANREEL_AP_preferences
    assert cls.is_registered
    assert cls.bl_idname == preferences.ROOT_PACKAGE == "addon"     # a checkout, not an extension
    # Not enabled through addon_utils here: defaults, and the cache outside the repository.
    monkeypatch.setenv("SCANREEL_CACHE", str(tmp_path / "cache"))
    assert preferences.cache_dir() == tmp_path / "cache" and (tmp_path / "cache").is_dir()
    assert preferences.render_device() == 'AUTO' and preferences.render_threads() == 0
    scene = bpy.context.scene
    configure_render(scene, FilmOptions(threads=3, device="CPU"))
    assert scene.render.threads_mode == 'FIXED' and scene.render.threads == 3
    configure_render(scene, FilmOptions())
    assert scene.render.threads_mode == 'AUTO'


def _scanreel_rna_texts(bpy):
    """(where, text) of every name and description ScanReel's classes show in Blender's UI."""
    from addon import blender as layer
    out = []
    for module in layer.MODULES:
        for cls in module.classes:
            if issubclass(cls, bpy.types.Operator):
                group, name = cls.bl_idname.split(".")
                rna = getattr(getattr(bpy.ops, group), name).get_rna_type()
            else:
                rna = cls.bl_rna
            out.append((cls.__name__, rna.description))
            for prop in rna.properties:
                where = f"{cls.__name__}.{prop.identifier}"
                out += [(where, prop.name), (where, prop.description)]
                for item in getattr(prop, "enum_items", ()):
                    out += [(where, item.name), (where, item.description)]
    return out


def test_ui_words_are_spelt_as_blender_spells_them(blender):
    texts = _scanreel_rna_texts(blender)
    assert len(texts) > 100
    british = [(where, text) for where, text in texts
               if any(w in text.lower() for w in ("colour", "normalis", "centre", "grey"))]
    assert british == []


def test_area_power_is_watts_per_square_metre_not_a_power_unit(blender):
    from addon.blender.ops_film import FilmSettings
    prop = FilmSettings.bl_rna.properties["area_power"]
    assert prop.unit == 'NONE' and "per square metre" in prop.description


@pytest.mark.parametrize("module", sorted(p.name for p in (ROOT / "addon" / "blender").glob("ops_*.py")))
def test_operator_reports_are_translation_templates(module):
    """Every message an operator reports is a pgettext_rpt template (values filled in after), not
    an f-string or a bare literal Blender could never find in a translation table."""
    tree = ast.parse((ROOT / "addon" / "blender" / module).read_text())
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) in (
                "report", "finished", "cancelled"):
            message = node.args[-1] if node.args else None
            if isinstance(message, (ast.JoinedStr, ast.Constant)):
                bad.append(node.lineno)
    assert bad == []
