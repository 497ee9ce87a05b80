"""Imports that leave no point give a one-line message and create nothing (was KeyError 'position')."""

import pytest

from tests.blender.test_import import datablock_counts

EMPTY_PLY = ("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n")


def test_valid_file_with_zero_points(clean_scene, tmp_path):
    bpy = clean_scene
    path = tmp_path / "empty.ply"
    path.write_text(EMPTY_PLY)
    before = datablock_counts(bpy)
    with pytest.raises(RuntimeError, match=r"empty\.ply: the file holds no points"):
        bpy.ops.import_scene.scanreel_points(filepath=str(path))
    assert datablock_counts(bpy) == before


@pytest.mark.parametrize("options, says", [
    ({"use_crop": True, "crop_min": (100, 100, 100), "crop_max": (200, 200, 200)}, "crop box"),
    ({"max_range": 0.001}, "maximum range"),
])
def test_options_that_remove_every_point(clean_scene, tmp_path, options, says):
    bpy = clean_scene
    path = tmp_path / "far.pts"
    path.write_text("3\n1 2 3\n4 5 6\n7 8 9\n")
    before = datablock_counts(bpy)
    with pytest.raises(RuntimeError, match=rf"far\.pts: the {says}.*removed all 3 points; the points lie"):
        bpy.ops.import_scene.scanreel_points(filepath=str(path), use_scene_settings=False, **options)
    assert datablock_counts(bpy) == before


def test_empty_mesh_is_no_key_error(clean_scene):
    import numpy as np
    from addon.blender import mesh_bridge
    mesh = mesh_bridge.new_mesh("empty", np.zeros((0, 3)))
    assert len(mesh.vertices) == 0
    clean_scene.data.meshes.remove(mesh)
