"""The Triangulate operator and Mesh panel on the real bpy module: scans imported by the
import operator are meshed like the core does, colours follow, errors leave the scene as it was."""

import numpy as np
import pytest

PUMP_PTX = ("pump-ptx-pts-derived", "pump_stride2.ptx")


def import_scan(bpy, path):
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path)) == {'FINISHED'}
    obj = bpy.context.view_layer.objects.active
    assert obj.type == 'MESH' and len(obj.data.polygons) == 0
    return obj


def scene_state(bpy):
    return (sorted(o.name for o in bpy.data.objects), sorted(m.name for m in bpy.data.meshes),
            sorted((o.name, o.hide_get()) for o in bpy.context.view_layer.objects))


@pytest.mark.smoke
def test_registered(clean_scene):
    bpy = clean_scene
    assert hasattr(bpy.types, "OBJECT_OT_scanreel_triangulate")
    assert bpy.types.VIEW3D_PT_scanreel_mesh.bl_parent_id == "VIEW3D_PT_scanreel"
    settings = bpy.context.scene.scanreel.mesh
    assert settings.projection == 'AUTO' and settings.use_grid
    items = {i.identifier for i in settings.bl_rna.properties["projection"].enum_items}
    assert items == {'AUTO', 'SPHERICAL', 'PLANE', 'XY'}
    assert settings.max_incidence == pytest.approx(np.radians(85))


@pytest.mark.smoke
def test_triangulate_pump_matches_core_and_keeps_colours(clean_scene, shared_data):
    bpy = clean_scene
    from addon.blender.mesh_bridge import get_point_attribute, mesh_positions, mesh_triangles
    from addon.core.scanmesh import mesh_scan_set
    from addon.formats import read

    path = shared_data.joinpath(*PUMP_PTX)
    scan = import_scan(bpy, path)
    scan_name = scan.name
    assert bpy.ops.object.scanreel_triangulate() == {'FINISHED'}
    result = bpy.context.view_layer.objects.active
    assert result.name != scan_name and result.type == 'MESH'
    assert bpy.data.objects[scan_name].hide_get()                    # default: hide the scan
    mesh = result.data
    assert not mesh.validate()
    triangles, _ = mesh_triangles(mesh)
    positions = mesh_positions(mesh)
    # the core on the file gives the same mesh (the import's float32 recentring may flip a
    # borderline filter decision, hence the tolerance)
    ref_positions, ref_triangles, ref_birth = mesh_scan_set(read(path))
    assert abs(len(triangles) - len(ref_triangles)) <= 0.005 * len(ref_triangles)
    offset = np.asarray(result["scanreel_offset"])
    assert np.allclose(np.asarray(scan["scanreel_offset"]), offset)
    assert np.abs((positions + offset).min(axis=0) - ref_positions.min(axis=0)).max() < 1e-3
    # colour and intensity follow their vertices
    colors = get_point_attribute(mesh, "Col")
    intensity = get_point_attribute(mesh, "intensity")
    assert colors is not None and colors.dtype == np.uint8 and intensity is not None
    scan_set = read(path)
    key = {tuple(np.round(p, 3)): i for i, p in enumerate(scan_set.positions)}
    sample = np.linspace(0, len(positions) - 1, 200).astype(int)
    for v in sample:
        i = key[tuple(np.round(positions[v] + offset, 3))]
        assert (colors[v] == scan_set.colors[i]).all()
        assert intensity[v] == pytest.approx(scan_set.intensity[i], abs=1e-6)
    assert mesh.color_attributes.active_color.name == "Col"
    for k in ("scanreel_source", "scanreel_pose", "scanreel_origin"):
        assert k in result


def test_selected_vertices_and_replace(clean_scene, shared_data):
    bpy = clean_scene
    scan = import_scan(bpy, shared_data.joinpath(*PUMP_PTX))
    scan_name = scan.name
    n = len(scan.data.vertices)
    co = np.empty(3 * n, np.float32)
    scan.data.vertices.foreach_get("co", co)
    x = co[0::3]
    selected = x < np.median(x)
    scan.data.vertices.foreach_set("select", selected)
    assert bpy.ops.object.scanreel_triangulate(only_selected=True, source='REPLACE') == {'FINISHED'}
    result = bpy.context.view_layer.objects.active
    assert scan_name not in bpy.data.objects                          # replaced
    assert 0 < len(result.data.vertices) <= selected.sum()
    rco = np.empty(3 * len(result.data.vertices), np.float32)
    result.data.vertices.foreach_get("co", rco)
    assert rco[0::3].max() <= np.median(x) + 1e-6
    assert not [m for m in bpy.data.meshes if m.users == 0]           # no orphan left


def test_projection_xy_on_a_terrain_object(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import new_mesh, new_object

    rng = np.random.default_rng(0)
    xy = rng.random((400, 2)) * 10
    points = np.column_stack([xy, np.sin(xy[:, 0])])
    obj = new_object("terrain", new_mesh("terrain", points, None,
                                         {"Col": rng.integers(0, 255, (400, 3)).astype(np.uint8)}))
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.scanreel_triangulate(projection='XY', source='KEEP') == {'FINISHED'}
    result = bpy.context.view_layer.objects.active
    assert len(result.data.polygons) > 700 and not obj.hide_get()
    normals = np.empty(3 * len(result.data.polygons), np.float32)
    result.data.polygons.foreach_get("normal", normals)
    assert (normals[2::3] > 0).all()


def test_errors_leave_the_scene_unchanged(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import new_mesh, new_object

    line = np.column_stack([np.arange(20.0), np.zeros(20), np.zeros(20)])
    obj = new_object("line", new_mesh("line", line))
    bpy.context.view_layer.objects.active = obj
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match="collinear"):
        bpy.ops.object.scanreel_triangulate(projection='XY')
    assert scene_state(bpy) == before
    tiny = new_object("tiny", new_mesh("tiny", line[:2]))
    bpy.context.view_layer.objects.active = tiny
    before = scene_state(bpy)
    with pytest.raises(RuntimeError, match="need at least 3"):
        bpy.ops.object.scanreel_triangulate()
    assert scene_state(bpy) == before


@pytest.mark.smoke
def test_poll_message(clean_scene):
    bpy = clean_scene
    bpy.context.view_layer.objects.active = None
    with pytest.raises(RuntimeError, match="No active mesh"):
        bpy.ops.object.scanreel_triangulate()


def test_triangulate_selected_stations_fuses_them(clean_scene, shared_data):
    """Two stations (libptx's PTX) selected together: one fused mesh by default, joined on request."""
    bpy = clean_scene
    from addon.blender.mesh_bridge import mesh_triangles
    from addon.core.scanmesh import mesh_scan_set
    from addon.formats import read

    path = shared_data / "ptx-libptx" / "points.ptx"
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path)) == {'FINISHED'}
    stations = [o for o in bpy.data.objects if o.type == 'MESH']
    assert len(stations) == 2
    for obj in stations:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = stations[0]
    names = {o.name for o in stations}
    assert bpy.ops.object.scanreel_triangulate() == {'FINISHED'}
    fused = bpy.context.view_layer.objects.active
    assert fused.name not in names
    assert all(bpy.data.objects[n].hide_get() for n in names)        # both stations hidden
    fused_tris, _ = mesh_triangles(fused.data)
    core = mesh_scan_set(read(path))[1]                                # fused: two stations
    assert abs(len(fused_tris) - len(core)) <= 0.01 * len(core) + 2
    # joined instead: each station's own mesh, as the core gives with fuse=False
    for n in names:
        bpy.data.objects[n].hide_set(False)
        bpy.data.objects[n].select_set(True)
    fused.select_set(False)
    bpy.context.view_layer.objects.active = bpy.data.objects[stations[0].name]
    assert bpy.ops.object.scanreel_triangulate(fuse_stations=False) == {'FINISHED'}
    joined_tris, _ = mesh_triangles(bpy.context.view_layer.objects.active.data)
    plain = mesh_scan_set(read(path), fuse=False)[1]
    assert abs(len(joined_tris) - len(plain)) <= 0.01 * len(plain) + 2
