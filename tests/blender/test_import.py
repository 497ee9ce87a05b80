"""import_scene.scanreel_points and create_scan_objects on real files and bad input."""

import numpy as np
import pytest

from addon.formats import read

PTS = "3\n1.5 2.0 3.0 -2048 255 0 0\n10.0 20.0 30.0 0 0 255 0\n4.0 5.0 6.0 2047 0 0 255\n"


def datablock_counts(bpy):
    return {name: len(getattr(bpy.data, name)) for name in
            ("objects", "meshes", "materials", "node_groups", "collections")}


def scene_objects(bpy):
    return sorted(o.name for o in bpy.context.scene.objects)


@pytest.mark.smoke
def test_import_tiny_pts(clean_scene, tmp_path):
    bpy = clean_scene
    from addon.blender import mesh_bridge
    path = tmp_path / "tiny.pts"
    path.write_text(PTS)
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path)) == {'FINISHED'}
    # One station: one object named after the file, no empty, no "tiny.001".
    assert scene_objects(bpy) == ["tiny"]
    obj = bpy.data.objects["tiny"]
    assert obj.type == 'MESH' and obj.parent is None and len(obj.data.polygons) == 0
    offset = np.array(obj["scanreel_offset"])
    positions = mesh_bridge.mesh_positions(obj.data) + offset
    np.testing.assert_allclose(positions, [[1.5, 2, 3], [10, 20, 30], [4, 5, 6]], atol=1e-6)
    assert obj.data.attributes["Col"].data_type == 'BYTE_COLOR'
    assert obj.data.attributes["Col"].domain == 'POINT'
    assert mesh_bridge.get_point_attribute(obj.data, "Col").tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255]]
    np.testing.assert_allclose(mesh_bridge.get_point_attribute(obj.data, "intensity"), [0, 2048 / 4095, 1], atol=1e-6)
    assert obj["scanreel_source"] == str(path)
    assert obj["scanreel_station"] == "tiny"
    assert len(obj["scanreel_pose"]) == 16 and len(obj["scanreel_origin"]) == 3
    assert np.array(obj.matrix_world).tolist() == np.eye(4).tolist()
    assert not obj.data.validate()


@pytest.mark.smoke
def test_bad_file_leaves_scene_unchanged(clean_scene, tmp_path):
    bpy = clean_scene
    path = tmp_path / "bad.pts"
    path.write_text("3\n1 2 3\n4 5 x\n7 8 9\n")
    before = datablock_counts(bpy)
    with pytest.raises(RuntimeError, match="line 3"):
        bpy.ops.import_scene.scanreel_points(filepath=str(path))
    assert datablock_counts(bpy) == before


def test_bad_second_file_cancels_the_whole_import(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "good.pts").write_text(PTS)
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n1\n")
    before = datablock_counts(bpy)
    with pytest.raises(RuntimeError, match="unknown property type"):
        bpy.ops.import_scene.scanreel_points(directory=str(tmp_path), files=[{"name": "good.pts"}, {"name": "bad.ply"}])
    assert datablock_counts(bpy) == before


def test_failure_while_building_rolls_back(clean_scene, monkeypatch):
    bpy = clean_scene
    from addon.blender import mesh_bridge, ops_import
    from addon.core.scanset import Scan, ScanSet
    s = ScanSet(np.random.default_rng(0).random((100, 3)), None, None, None,
                [Scan("a", np.eye(4), np.zeros(3), 0, 50), Scan("b", np.eye(4), np.zeros(3), 50, 100)], "mem")
    calls = []
    real = mesh_bridge.new_mesh

    def failing(name, *args, **kwargs):
        calls.append(name)
        if len(calls) == 2:
            raise ValueError("simulated failure")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(mesh_bridge, "new_mesh", failing)
    before = datablock_counts(bpy)
    with pytest.raises(ValueError, match="simulated"):
        ops_import.create_scan_objects(bpy.context, s, "x", as_points=True)
    assert datablock_counts(bpy) == before


def test_several_files_and_stations(clean_scene, shared_data):
    bpy = clean_scene
    folder = shared_data / "ptx-libptx"
    res = bpy.ops.import_scene.scanreel_points(directory=str(folder), files=[{"name": "points.ptx"}])
    assert res == {'FINISHED'}
    root = bpy.data.objects["points"]
    children = sorted(root.children, key=lambda o: o.name)
    assert [len(o.data.vertices) for o in children] == [673, 90]
    assert list(children[0]["scanreel_grid_shape"]) == [32, 25]
    assert "grid_index" in children[0].data.attributes
    reference = read(folder / "points.ptx")
    from addon.blender import mesh_bridge
    got = mesh_bridge.mesh_positions(children[1].data) + np.array(children[1]["scanreel_offset"])
    np.testing.assert_allclose(got, reference.positions[reference.scans[1].slice], atol=1e-5)
    np.testing.assert_allclose(np.array(children[1]["scanreel_pose"]).reshape(4, 4), reference.scans[1].pose)
    np.testing.assert_allclose(children[1]["scanreel_origin"], reference.scans[1].origin)


def test_merged_and_subsampled(clean_scene, shared_data):
    bpy = clean_scene
    path = shared_data / "ptx-libptx" / "points.ptx"
    bpy.ops.import_scene.scanreel_points(filepath=str(path), per_station=False, subsample='EVERY_NTH', every_nth=2)
    assert scene_objects(bpy) == ["points"]
    obj = bpy.data.objects["points"]
    assert len(obj.data.vertices) == 337 + 45
    assert "station" in obj.data.attributes


@pytest.mark.smoke
@pytest.mark.parametrize("up_axis, turned", [('Y', True), ('AUTO', True), ('Z', False)])
def test_up_axis_turns_a_y_up_range_scan_to_z(clean_scene, shared_data, up_axis, turned):
    # the Stanford scans are Y-up: imported as they are, the bunny lies on its side
    bpy = clean_scene
    from addon.blender import mesh_bridge
    path = shared_data / "stanford-bunny-range" / "bun000.ply"
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path), up_axis=up_axis) == {'FINISHED'}
    obj = bpy.data.objects["bun000"]
    got = mesh_bridge.mesh_positions(obj.data) + np.array(obj["scanreel_offset"])
    reference = read(path)
    if turned:
        np.testing.assert_allclose(got[:, 2], reference.positions[:, 1], atol=1e-6)
        np.testing.assert_allclose(got[:, 1], -reference.positions[:, 2], atol=1e-6)
    else:         # Z keeps the file's axes (AUTO: one station says nothing about a turntable,
        # and the bunny's flat base says Y, addon.core.up_axis.resting_up_axis)
        np.testing.assert_allclose(got, reference.positions, atol=1e-6)


def test_large_coordinates_recentred_and_exported_exactly(clean_scene, tmp_path):
    bpy = clean_scene
    rng = np.random.default_rng(2)
    positions = np.round(np.array([5.0e6, 1.0e7, 250.0]) + rng.uniform(0, 100, (500, 3)), 3)
    (tmp_path / "survey.xyz").write_text("".join("%.3f %.3f %.3f\n" % tuple(p) for p in positions))
    bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "survey.xyz"))
    obj = bpy.data.objects["survey"]
    offset = np.array(obj["scanreel_offset"])
    assert offset[0] >= 5e6 and offset[1] >= 1e7
    for name in ("out.ply", "out.pts"):
        bpy.ops.object.select_all(action='DESELECT')
        obj.select_set(True)
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.export_scene.scanreel_points(filepath=str(tmp_path / name)) == {'FINISHED'}
        back = read(tmp_path / name)
        assert np.abs(back.positions - positions).max() < 1e-3


def test_export_round_trip_keeps_colour_and_intensity(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "tiny.pts").write_text(PTS)
    bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"))
    bpy.context.view_layer.objects.active = bpy.data.objects["tiny"]
    bpy.ops.export_scene.scanreel_points(filepath=str(tmp_path / "back.ply"))
    a, b = read(tmp_path / "tiny.pts"), read(tmp_path / "back.ply")
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
    assert (a.colors == b.colors).all()
    np.testing.assert_allclose(a.intensity, b.intensity, atol=1e-6)


def test_export_refuses_without_a_mesh(clean_scene):
    op = clean_scene.ops.export_scene.scanreel_points
    assert not op.poll()
    with pytest.raises(RuntimeError, match="No selected or active mesh"):
        op(filepath="/tmp/never.ply")


def test_points_display_renders_colour(clean_scene, shared_data):
    bpy = clean_scene
    from addon.blender.ops_import import create_scan_objects
    s = read(shared_data / "pump-ptx-pts-derived" / "pump_stride2.ptx")
    root, objects = create_scan_objects(bpy.context, s, "pump", as_points=True)
    (obj,) = objects
    mod = obj.modifiers["ScanReel Points"]
    assert mod.type == 'NODES' and mod.node_group.name == "ScanReel Points"
    radius = next(v for k, v in mod.items() if isinstance(v, float))
    assert 0.001 < radius < 0.05  # 0.6 x the stride-2 pump spacing (about 1 cm)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    if hasattr(evaluated, "evaluated_geometry"):  # 4.4+: the evaluated result is a point cloud
        geometry = evaluated.evaluated_geometry()
        assert geometry.pointcloud is not None and len(geometry.pointcloud.points) == s.n_points
        assert geometry.mesh is None or len(geometry.mesh.vertices) == 0
    mat = obj.data.materials[0]
    attr = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeAttribute")
    assert attr.attribute_name == "Col" and attr.attribute_type == 'GEOMETRY'
    assert any(l.to_node.type == 'BSDF_PRINCIPLED' and l.to_socket.name == "Base Color" for l in attr.outputs["Color"].links)
    # A second import reuses the node group and material.
    create_scan_objects(bpy.context, s, "pump2", as_points=True)
    assert len([g for g in bpy.data.node_groups if g.name.startswith("ScanReel Points")]) == 1


def test_e57_and_bunny_conf_import(clean_scene, shared_data):
    bpy = clean_scene
    bpy.ops.import_scene.scanreel_points(filepath=str(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57"))
    obj = bpy.data.objects["pumpAVisualReferenceImage"]
    assert len(obj.data.vertices) == 155201
    assert list(obj["scanreel_grid_shape"]) == [1074, 345]
    bpy.ops.import_scene.scanreel_points(filepath=str(shared_data / "stanford-bunny-range" / "bun.conf"))
    stations = bpy.data.objects["bun"].children
    assert len(stations) == 10
    assert sum(len(o.data.vertices) for o in stations) == 362272
    assert all(list(o["scanreel_grid_shape"]) == [400, 512] for o in stations)
    bpy.ops.import_scene.scanreel_points(filepath=str(shared_data / "las-autzen" / "autzen_trim.laz"))
    las = bpy.data.objects["autzen_trim"]
    assert len(las.data.vertices) == 110000
    assert np.all(np.array(las["scanreel_offset"])[:2] > 1e5)  # survey coordinates recentred


def test_scene_settings_feed_the_operator(clean_scene, tmp_path):
    bpy = clean_scene
    (tmp_path / "tiny.pts").write_text(PTS)
    settings = bpy.context.scene.scanreel.imports
    settings.subsample = 'EVERY_NTH'
    settings.every_nth = 2
    bpy.ops.import_scene.scanreel_points(filepath=str(tmp_path / "tiny.pts"), use_scene_settings=True)
    assert len(bpy.data.objects["tiny"].data.vertices) == 2


def test_menus_and_file_handler_registered(blender):
    assert blender.types.IMPORT_SCENE_FH_scanreel_points.bl_import_operator == "import_scene.scanreel_points"
    assert ".ptx" in blender.types.IMPORT_SCENE_FH_scanreel_points.bl_file_extensions
    from addon.blender import ops_import
    assert ops_import.menu_import in blender.types.TOPBAR_MT_file_import._dyn_ui_initialize()


BAD_FILES = {
    "empty.pts": b"",
    "binary.pts": bytes(range(256)) * 8,
    "count.pts": b"5\n1 2 3\n4 5 6\n",
    "nan.xyz": b"1 2 3\nnan 5 6\n",
    "columns.txt": b"1 2 3\n4 5 6 7\n",
    "unknown.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float16 x\nend_header\n",
    "truncated.ptx": b"2\n2\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 2 3 0.5\n",
    "broken.e57": b"ASTM-E57" + bytes(1024),
    "broken.laz": b"LASF" + bytes(400),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_operator_reports_bad_input_and_changes_nothing(clean_scene, tmp_path, name):
    bpy = clean_scene
    path = tmp_path / name
    path.write_bytes(BAD_FILES[name])
    before = datablock_counts(bpy)
    with pytest.raises(RuntimeError, match=name.replace(".", r"\.")):
        bpy.ops.import_scene.scanreel_points(filepath=str(path))
    assert datablock_counts(bpy) == before
    assert "scanreel_offset" not in bpy.context.scene


def test_drag_and_drop_invoke_imports_without_a_browser(clean_scene, tmp_path):
    """A FileHandler drop invokes the operator with directory + files already set."""
    bpy = clean_scene
    (tmp_path / "a.pts").write_text(PTS)
    (tmp_path / "b.xyz").write_text("1 2 3\n4 5 6\n")
    res = bpy.ops.import_scene.scanreel_points('INVOKE_DEFAULT', directory=str(tmp_path),
                                               files=[{"name": "a.pts"}, {"name": "b.xyz"}])
    assert res == {'FINISHED'}
    assert {"a", "b"} <= set(bpy.data.objects.keys())
    # Both files share one offset so they line up.
    assert list(bpy.data.objects["a"]["scanreel_offset"]) == list(bpy.data.objects["b"]["scanreel_offset"])


def test_export_several_stations_into_one_file(clean_scene, shared_data, tmp_path):
    bpy = clean_scene
    path = shared_data / "ptx-libptx" / "points.ptx"
    bpy.ops.import_scene.scanreel_points(filepath=str(path))
    stations = bpy.data.objects["points"].children
    for obj in stations:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = stations[0]
    assert bpy.ops.export_scene.scanreel_points(filepath=str(tmp_path / "both.pts"), file_format='PTS') == {'FINISHED'}
    back, ref = read(tmp_path / "both.pts"), read(path)
    assert back.n_points == ref.n_points == 763
    key = lambda p: np.lexsort(p.T)  # noqa: E731  (selection order is not file order)
    np.testing.assert_allclose(back.positions[key(back.positions)], ref.positions[key(ref.positions)], atol=1e-5)


def test_points_render_in_cycles_with_their_colour(clean_scene, tmp_path):
    """Straight from the cloud, as the paper's film: red points must render red."""
    bpy = clean_scene
    from addon.blender.ops_import import create_scan_objects
    from addon.core.scanset import Scan, ScanSet
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 60), np.linspace(-1, 1, 60)), -1).reshape(-1, 2)
    colors = np.zeros((len(grid), 3), np.uint8)
    colors[:, 0] = 230
    colors[:, 2] = 20
    s = ScanSet(np.column_stack([grid, np.zeros(len(grid))]), colors, None, None,
                [Scan("a", np.eye(4), np.zeros(3), 0, len(grid))], "mem")
    create_scan_objects(bpy.context, s, "cloud", as_points=True)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0, 0, 3)
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", 'SUN'))
    scene.collection.objects.link(sun)
    sun.data.energy = 3
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 4
    scene.cycles.device = 'CPU'
    scene.cycles.seed = 1
    scene.render.resolution_x = scene.render.resolution_y = 32
    scene.render.filepath = str(tmp_path / "points.png")
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(tmp_path / "points.png"))
    pixels = np.empty(32 * 32 * 4, np.float32)
    image.pixels.foreach_get(pixels)
    mean = pixels.reshape(-1, 4)[:, :3].mean(axis=0)
    assert mean[0] > 0.2 and mean[0] > 4 * mean[1] and mean[0] > 4 * mean[2], mean


def test_import_progress_maps_each_readers_fraction_into_its_step(blender):
    """Readers call progress(fraction, message) (addon.core.progress); the bar counts steps."""
    import types

    from addon.blender.ops_import import _Progress

    calls = []
    wm = types.SimpleNamespace(progress_begin=lambda lo, hi: calls.append(("begin", lo, hi)),
                               progress_update=calls.append, progress_end=lambda: calls.append("end"))
    progress = _Progress(types.SimpleNamespace(window_manager=wm, window=object()), 4)
    progress.within(1)(0.5, "rows 10/20")
    progress.within(2)(1.0)  # the fraction-only form works too
    progress.end()
    assert calls == [("begin", 0, 4), 1.5, 3.0, "end"]
