import numpy as np
import pytest

from tests import meshes

pytestmark = pytest.mark.smoke


def grid_mesh(n):
    """An n x n grid of unit cells over a sine ridge (:func:`tests.meshes.grid`)."""
    return meshes.grid(n, lambda x, y: np.sin(x), lo=0.0, hi=n - 1.0)


def test_arrays_round_trip_exactly(clean_scene):
    from addon.blender import mesh_bridge
    positions, triangles = grid_mesh(4)
    rng = np.random.default_rng(1)
    colors = rng.integers(0, 256, (len(positions), 3), dtype=np.uint8)
    intensity = rng.random(len(positions)).astype(np.float32)
    grid = np.arange(len(positions), dtype=np.int32)
    mesh = mesh_bridge.new_mesh("grid", positions, triangles,
                                {"Col": colors, "intensity": intensity, "grid_index": grid})
    assert mesh.validate() is False  # False means nothing had to be fixed
    np.testing.assert_array_equal(mesh_bridge.mesh_positions(mesh), positions.astype(np.float32))
    tris, was_split = mesh_bridge.mesh_triangles(mesh)
    assert not was_split
    np.testing.assert_array_equal(tris, triangles)
    np.testing.assert_array_equal(mesh_bridge.get_point_attribute(mesh, "Col"), colors)
    np.testing.assert_array_equal(mesh_bridge.get_point_attribute(mesh, "intensity"), intensity)
    np.testing.assert_array_equal(mesh_bridge.get_point_attribute(mesh, "grid_index"), grid)
    assert mesh.color_attributes.active_color.name == "Col"


def test_attribute_path_equals_public_loops_path(clean_scene):
    """The fast .corner_vert route builds the same mesh as the public loops API."""
    from addon.blender import mesh_bridge
    positions, triangles = grid_mesh(5)
    fast = mesh_bridge.new_mesh("fast", positions, triangles)
    slow = clean_scene.data.meshes.new("slow")
    slow.vertices.add(len(positions))
    slow.vertices.foreach_set("co", positions.astype(np.float32).ravel())
    slow.loops.add(triangles.size)
    slow.loops.foreach_set("vertex_index", triangles.ravel())
    slow.polygons.add(len(triangles))
    slow.polygons.foreach_set("loop_start", np.arange(0, triangles.size, 3, dtype=np.int32))
    slow.update(calc_edges=True)
    np.testing.assert_array_equal(mesh_bridge.mesh_triangles(fast)[0], mesh_bridge.mesh_triangles(slow)[0])
    assert len(fast.edges) == len(slow.edges) == len(meshes.edge_use_counts(triangles)[0])


def test_quads_are_triangulated_on_read(clean_scene):
    from addon.blender import mesh_bridge
    mesh = clean_scene.data.meshes.new("quad")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    tris, was_split = mesh_bridge.mesh_triangles(mesh)
    assert was_split and tris.shape == (2, 3)


def test_transaction_rolls_back_every_datablock(clean_scene):
    from addon.blender import mesh_bridge
    bpy = clean_scene
    before = (len(bpy.data.objects), len(bpy.data.meshes))
    with pytest.raises(ValueError):
        with mesh_bridge.DataTransaction() as tx:
            mesh = tx.add(mesh_bridge.new_mesh("a", np.zeros((3, 3))))
            mesh_bridge.new_object("a", mesh, tx=tx)
            mesh_bridge.set_point_attribute(mesh, "bad", np.zeros(7))  # wrong length
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == before


def test_bad_attribute_leaves_no_orphan_mesh(clean_scene):
    from addon.blender import mesh_bridge
    n_meshes = len(clean_scene.data.meshes)
    with pytest.raises(ValueError, match="3 values for 4 vertices"):
        mesh_bridge.new_mesh("x", np.zeros((4, 3)), None, {"intensity": np.zeros(3)})
    assert len(clean_scene.data.meshes) == n_meshes
