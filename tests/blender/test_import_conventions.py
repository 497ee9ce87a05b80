"""The importer follows Blender's own (glTF, PLY, OBJ): drag and drop in the 3D viewport and the
Outliner with an options popup, other programs' files left to Blender's importers, PLY meshes with
their faces, one object per single-station file, LAS units and coordinate systems, clear messages
when nothing is left to import."""

import os
from types import SimpleNamespace

import numpy as np
import pytest

from addon.formats import read

PTS = "3\n1.5 2.0 3.0 -2048 255 0 0\n10.0 20.0 30.0 0 0 255 0\n4.0 5.0 6.0 2047 0 0 255\n"


def area_of(bpy, kind):
    window = bpy.context.window
    return window, next(a for a in window.screen.areas if a.type == kind)


def test_drop_targets_are_the_viewport_and_the_outliner(blender):
    bpy = blender
    handler = bpy.types.IMPORT_SCENE_FH_scanreel_points
    for kind, expected in (("VIEW_3D", True), ("OUTLINER", True), ("PROPERTIES", False)):
        window, area = area_of(bpy, kind)
        with bpy.context.temp_override(window=window, area=area):
            assert bool(handler.poll_drop(bpy.context)) is expected, kind
    window, area = area_of(bpy, "OUTLINER")
    mode = area.spaces.active.display_mode
    try:
        area.spaces.active.display_mode = 'SCENES'          # Blender's importers refuse it too
        with bpy.context.temp_override(window=window, area=area):
            assert not handler.poll_drop(bpy.context)
    finally:
        area.spaces.active.display_mode = mode


class _Files(list):
    def clear(self):
        del self[:]

    def add(self):
        self.append(SimpleNamespace(name=""))
        return self[-1]


def dropped(directory, *names, **props):
    """What the FileHandler hands the operator on a drop (filepath, directory, files set), as a
    stand-in ``self`` (background bpy never calls invoke: see shared notes) that records popups."""
    from addon.blender.ops_import import IMPORT_SCENE_OT_scanreel_points as Op

    class Drop:
        invoke = Op.invoke
        invoke_dropped = Op.invoke_dropped
        _keep_only = Op._keep_only
        _copy_scene_settings = Op._copy_scene_settings

        def __init__(self):
            self.directory = str(directory)
            self.filepath = os.path.join(str(directory), names[0])
            self.files = _Files(SimpleNamespace(name=n) for n in names)
            self.convert_units, self.use_crop, self.up_axis = True, False, 'Z'
            self.crop_min, self.crop_max = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            self.__dict__.update(props)
            given = {"filepath", "directory", "files", *props}
            self.properties = SimpleNamespace(is_property_set=lambda key: key in given)
            self.popups, self.reports = 0, []

        def invoke_popup(self, context):
            self.popups += 1
            return {'RUNNING_MODAL'}

        def report(self, kind, message):
            self.reports.append((set(kind), message))

    return Drop()


def test_drop_opens_the_options_popup_and_imports_nothing_yet(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "tiny.pts").write_text(PTS)
    op = dropped(tmp_path, "tiny.pts")
    assert op.invoke(bpy.context, None) == {'RUNNING_MODAL'}
    assert op.popups == 1 and not op.reports and len(bpy.data.objects) == 0


def test_drop_fills_the_crop_box_with_the_scans_bounds(clean_scene, shared_data):
    folder = shared_data / "las-autzen"
    op = dropped(folder, "autzen_trim.laz")
    op.invoke(clean_scene.context, None)
    metres = read(folder / "autzen_trim.laz")
    np.testing.assert_allclose(op.crop_min, metres.positions.min(axis=0), atol=0.01)
    np.testing.assert_allclose(op.crop_max, metres.positions.max(axis=0), atol=0.01)
    feet = dropped(folder, "autzen_trim.laz", convert_units=False)
    feet.invoke(clean_scene.context, None)
    assert 636001 < feet.crop_min[0] < 636002
    # the crop box is in the frame the Up Axis turns the scan into
    turned = dropped(folder, "autzen_trim.laz", up_axis='NEGATIVE_X')
    turned.invoke(clean_scene.context, None)
    expected = read(folder / "autzen_trim.laz", up_axis="-X").positions
    np.testing.assert_allclose(turned.crop_min, expected.min(axis=0), atol=0.01)
    np.testing.assert_allclose(turned.crop_max, expected.max(axis=0), atol=0.01)


def test_dropped_text_that_is_no_point_list_is_refused(clean_scene, tmp_path):
    (tmp_path / "notes.txt").write_text("Site visit notes\nbring the tripod\n")
    op = dropped(tmp_path, "notes.txt")
    assert op.invoke(clean_scene.context, None) == {'CANCELLED'}
    assert op.popups == 0 and "not a point list" in op.reports[0][1]
    (tmp_path / "points.csv").write_text("x,y,z\n1,2,3\n4,5,6\n")
    assert dropped(tmp_path, "points.csv").invoke(clean_scene.context, None) == {'RUNNING_MODAL'}


def test_dropped_ply_mesh_goes_to_blenders_ply_importer(clean_scene, shared_data):
    bpy = clean_scene
    op = dropped(shared_data / "stanford-bunny-mesh", "bun_zipper.ply")
    assert op.invoke(bpy.context, None) == {'CANCELLED'} and op.popups == 0
    (obj,) = bpy.data.objects            # made by Blender's own importer, not ScanReel's
    assert len(obj.data.polygons) == 69451 and "scanreel_source" not in obj


def test_ply_with_faces_imports_as_a_mesh(clean_scene, shared_data):
    bpy = clean_scene
    path = shared_data / "stanford-bunny-mesh" / "bun_zipper.ply"
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path)) == {'FINISHED'}
    assert [o.name for o in bpy.context.scene.objects] == ["bun_zipper"]
    obj = bpy.data.objects["bun_zipper"]
    assert len(obj.data.vertices) == 35947 and len(obj.data.polygons) == 69451
    assert not obj.data.validate()
    tris = np.zeros(69451 * 3, np.int32)
    obj.data.polygons.foreach_get("vertices", tris)
    np.testing.assert_array_equal(tris.reshape(-1, 3), read(path).triangles)


def test_autzen_in_metres_with_its_coordinate_system_and_classes(clean_scene, shared_data, tmp_path):
    bpy = clean_scene
    from addon.blender import mesh_bridge
    path = shared_data / "las-autzen" / "autzen_trim.laz"
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path)) == {'FINISHED'}
    obj = bpy.data.objects["autzen_trim"]
    feet = read(path, convert_units=False)
    world = mesh_bridge.mesh_positions(obj.data) + np.array(obj["scanreel_offset"])
    np.testing.assert_allclose(world, feet.positions * 0.3048, atol=1e-4)
    assert obj["scanreel_crs_wkt"] == feet.metadata["crs_wkt"]
    assert list(obj["scanreel_unit_scale"]) == [0.3048] * 3
    classes = obj.data.attributes["classification"]
    assert classes.data_type == 'INT' and classes.domain == 'POINT'
    np.testing.assert_array_equal(mesh_bridge.get_point_attribute(obj.data, "classification"),
                                  feet.point_attributes["classification"])
    assert "return_number" in obj.data.attributes
    # Export writes the coordinate system back, with coordinates in its own units (feet).
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert bpy.ops.export_scene.scanreel_points(filepath=str(tmp_path / "a.ply")) == {'FINISHED'}
    back = read(tmp_path / "a.ply", convert_units=False)
    assert back.metadata["crs_wkt"] == feet.metadata["crs_wkt"]
    np.testing.assert_allclose(back.positions, feet.positions, atol=1e-3)
    # Kept in feet on request.
    bpy.ops.import_scene.scanreel_points(filepath=str(path), convert_units=False)
    kept = bpy.data.objects["autzen_trim.001"]
    assert "scanreel_unit_scale" not in kept
    np.testing.assert_allclose(mesh_bridge.mesh_positions(kept.data) + np.array(kept["scanreel_offset"]),
                               feet.positions, atol=1e-3)


def test_an_unset_crop_box_is_the_scans_own(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "tiny.pts").write_text(PTS)
    bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"), use_crop=True)
    assert len(bpy.data.objects["tiny"].data.vertices) == 3
    bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"), use_crop=True,
                                         crop_max=(5, 5, 6))
    assert len(bpy.data.objects["tiny.001"].data.vertices) == 2


@pytest.mark.smoke
def test_nothing_left_to_import_says_why(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "tiny.pts").write_text(PTS)
    with pytest.raises(RuntimeError, match=r"tiny.pts.*the crop box .* removed all 3 points"):
        bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"), use_crop=True,
                                             crop_min=(100, 100, 100), crop_max=(200, 200, 200))
    with pytest.raises(RuntimeError, match="the maximum range 0.5 from each scanner removed all 3"):
        bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"), max_range=0.5)
    (tmp_path / "empty.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                        "property float y\nproperty float z\nend_header\n")
    with pytest.raises(RuntimeError, match="empty.ply: the file holds no points"):
        bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "empty.ply"))
    assert len(bpy.data.objects) == 0 and len(bpy.data.meshes) == 0
