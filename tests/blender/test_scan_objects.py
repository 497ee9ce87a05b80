"""The scan-object contract (addon.blender.scan_objects): ScanSet <-> objects, show as points."""

import numpy as np
import pytest


def _scan_set():
    from addon.core.scanset import Scan, ScanSet

    rng = np.random.default_rng(3)
    # survey coordinates: float32 alone would lose them to half a metre
    positions = np.array([512_345.0, 5_401_234.0, 312.0]) + rng.random((120, 3)) * 20.0
    colors = rng.integers(0, 256, (120, 3), dtype=np.uint8)
    intensity = rng.random(120).astype(np.float32)
    pose_b = np.eye(4)
    pose_b[:3, 3] = positions[80]
    grid = np.arange(40, dtype=np.int64)
    scans = [Scan("a", np.eye(4), positions[0], 0, 80),
             Scan("b", pose_b, positions[80], 80, 120, (5, 8), grid)]
    return ScanSet(positions, colors, intensity, None, scans, "mem.ptx")


def _build(bpy, scan_set, **kwargs):
    from addon.blender import scan_objects
    from addon.blender.mesh_bridge import DataTransaction
    from addon.formats import recentre_offset

    offset = recentre_offset(scan_set.positions)
    with DataTransaction() as tx:
        root, objects = scan_objects.build_scan_objects(scan_set, "scan", tx, offset=offset, **kwargs)
        for obj in ([root] if root is not None else []) + objects:
            bpy.context.scene.collection.objects.link(obj)
    return offset, root, objects


@pytest.mark.smoke
def test_round_trip_keeps_survey_coordinates_stations_and_grid(clean_scene):
    bpy = clean_scene
    from addon.blender import scan_objects

    s = _scan_set()
    offset, root, objects = _build(bpy, s)
    assert [o.name for o in objects] == ["a", "b"] and all(o.parent is root for o in objects)
    for obj in (root, *objects):
        np.testing.assert_array_equal(scan_objects.get_offset(obj), offset)
        assert obj[scan_objects.SOURCE] == "mem.ptx"
    assert list(objects[1][scan_objects.GRID_SHAPE]) == [5, 8]
    assert scan_objects.GRID_SHAPE not in objects[0]

    back = scan_objects.scan_set_from_objects(objects)
    # float32 vertices near the offset: well under a millimetre over a 20 m box
    np.testing.assert_allclose(back.positions, s.positions, atol=1e-3, rtol=0)
    assert np.abs(back.positions - s.positions).max() > 0  # really went through float32
    assert (back.colors == s.colors).all()
    np.testing.assert_allclose(back.intensity, s.intensity, atol=1e-6)
    assert back.normals is None and back.source == "a,b"
    assert [(sc.name, sc.start, sc.stop) for sc in back.scans] == [("a", 0, 80), ("b", 80, 120)]
    np.testing.assert_allclose(back.scans[1].pose, s.scans[1].pose)
    np.testing.assert_allclose(back.scans[1].origin, s.scans[1].origin)
    assert back.scans[1].grid_shape == (5, 8)
    assert (back.scans[1].grid_index == s.scans[1].grid_index).all()
    assert back.scans[0].grid_shape is None
    assert scan_objects.scan_set_from_objects(objects[:1], source="x").source == "x"


def test_round_trip_follows_a_moved_object(clean_scene):
    bpy = clean_scene
    from addon.blender import scan_objects

    s = _scan_set()
    _, _, objects = _build(bpy, s, per_station=False)
    (obj,) = objects
    assert obj[scan_objects.STATION] == "a,b" and scan_objects.GRID_SHAPE not in obj
    obj.location = (1.0, -2.0, 0.5)
    bpy.context.view_layer.update()
    back = scan_objects.scan_set_from_objects([obj])
    shift = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(back.positions, s.positions + shift, atol=1e-3, rtol=0)
    np.testing.assert_allclose(back.scans[0].origin, s.scans[0].origin + shift)
    assert scan_objects.station_pose(obj)[2]


def test_points_node_group_is_made_once_and_shared(clean_scene):
    bpy = clean_scene
    from addon.blender import scan_objects

    s = _scan_set()
    _, _, objects = _build(bpy, s, as_points=True, point_radius=0.02)
    _, _, more = _build(bpy, s, as_points=True, point_radius=0.03)
    groups = [g for g in bpy.data.node_groups if g.name.startswith(scan_objects.POINTS_GROUP)]
    assert len(groups) == 1
    materials = [m for m in bpy.data.materials if m.name.startswith(scan_objects.POINTS_MATERIAL)]
    assert len(materials) == 1
    group = groups[0]
    for obj, radius in ((objects[0], 0.02), (more[1], 0.03)):
        mod = obj.modifiers[scan_objects.POINTS_MODIFIER]
        assert mod.node_group == group
        assert mod[scan_objects.socket_id(group, "Radius")] == pytest.approx(radius)
        assert mod[scan_objects.socket_id(group, "Material")] == materials[0]
    # setting it up again (the film does) updates the modifier, adds none
    other = bpy.data.materials.new("other")
    scan_objects.add_points_display(objects[0], 0.5, other)
    assert len(objects[0].modifiers) == 1 and len(bpy.data.node_groups) == 1
    assert objects[0].modifiers[0][scan_objects.socket_id(group, "Material")] == other


def test_old_node_groups_are_reused(clean_scene):
    bpy = clean_scene
    from addon.blender import scan_objects

    # the film's group before the shared module: same sockets, other name, no tag
    old = bpy.data.node_groups.new(scan_objects.OLD_FILM_POINTS_GROUP, 'GeometryNodeTree')
    for name, kind in (("Geometry", 'NodeSocketGeometry'), ("Radius", 'NodeSocketFloat'),
                       ("Material", 'NodeSocketMaterial')):
        old.interface.new_socket(name, in_out='INPUT', socket_type=kind)
    assert scan_objects.points_node_group() == old
    assert old.name == scan_objects.POINTS_GROUP and len(bpy.data.node_groups) == 1

    # the importer's version 1: the material baked into Set Material, no Material input
    bpy.data.node_groups.remove(old)
    material = bpy.data.materials.new(scan_objects.POINTS_MATERIAL)
    v1 = bpy.data.node_groups.new(scan_objects.POINTS_GROUP, 'GeometryNodeTree')
    v1.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    v1.interface.new_socket("Radius", in_out='INPUT', socket_type='NodeSocketFloat')
    v1.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    v1.nodes.new("NodeGroupInput")
    set_material = v1.nodes.new("GeometryNodeSetMaterial")
    set_material.inputs["Material"].default_value = material
    v1["scanreel_points_version"] = 1
    v1["scanreel_material"] = material
    assert scan_objects.points_node_group() == v1 and len(bpy.data.node_groups) == 1
    socket = next(i for i in v1.interface.items_tree if i.name == "Material")
    assert socket.default_value == material  # modifiers saved with v1 keep their colour
    assert set_material.inputs["Material"].is_linked
    assert scan_objects.point_colour_material() == material
    assert scan_objects.points_node_group() == v1
