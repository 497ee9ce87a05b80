"""Register Stations in the real bpy module: the operator, Undo, failures, and the import option."""

import json

import numpy as np
import pytest

from tests.registration import MARKERS, ORIGINS, RADIUS, random_pose, scan_set_of, station


def two_stations(seed=21, markers=MARKERS):
    rng = np.random.default_rng(seed)
    error = random_pose(rng, 1.5, 8.0, ORIGINS[1])
    scan_set = scan_set_of([station(rng, ORIGINS[0], np.eye(4), markers, n_room=8000),
                            station(rng, ORIGINS[1], error, markers, n_room=8000)], ORIGINS[:2])
    return scan_set, error


def build(bpy, scan_set, name="site"):
    from addon.blender.ops_import import create_scan_objects

    _, objects = create_scan_objects(bpy.context, scan_set, name)
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for obj in objects:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    return objects


def world_points(obj):
    from addon.blender import mesh_bridge

    matrix = np.array(obj.matrix_world, np.float64)
    local = mesh_bridge.mesh_positions(obj.data)
    return local @ matrix[:3, :3].T + matrix[:3, 3] + np.array(obj["scanreel_offset"])


def test_register_stations_moves_the_second_station_home_and_undo_puts_it_back(clean_scene):
    bpy = clean_scene
    scan_set, error = two_stations()
    objects = build(bpy, scan_set)
    names = [o.name for o in objects]
    truth = world_points(objects[1]) @ np.linalg.inv(error)[:3, :3].T + np.linalg.inv(error)[:3, 3]
    bpy.ops.ed.undo_push(message="before")
    result = bpy.ops.object.scanreel_register_stations('EXEC_DEFAULT', True, register_method='MARKERS',
                                                      marker_radius=RADIUS)
    assert result == {'FINISHED'}
    moved = bpy.data.objects[names[1]]
    assert np.abs(world_points(moved) - truth).max() < 0.003
    assert np.allclose(np.array(bpy.data.objects[names[0]].matrix_world), np.eye(4))
    assert len(moved["scanreel_pose_previous"]) == 16
    bpy.ops.ed.undo()
    back = bpy.data.objects[names[1]]
    assert np.allclose(np.array(back.matrix_world), np.eye(4))


def test_register_stations_failure_changes_nothing(clean_scene):
    bpy = clean_scene
    scan_set, _ = two_stations(seed=22, markers=MARKERS[:2])
    objects = build(bpy, scan_set)
    with pytest.raises(RuntimeError, match=r"share 2 matching target\(s\), need 3"):
        bpy.ops.object.scanreel_register_stations(register_method='MARKERS', marker_radius=RADIUS)
    assert all(np.allclose(np.array(o.matrix_world), np.eye(4)) for o in objects)
    assert all("scanreel_pose_previous" not in o for o in objects)


def test_register_stations_needs_two_stations(clean_scene):
    bpy = clean_scene
    scan_set, _ = two_stations(seed=23)
    objects = build(bpy, scan_set)
    objects[1].select_set(False)
    with pytest.raises(RuntimeError, match="two or more"):
        bpy.ops.object.scanreel_register_stations()


def test_import_option_registers_and_writes_the_report(clean_scene, tmp_path):
    bpy = clean_scene
    from addon.formats.ptx import write_ptx

    scan_set, error = two_stations(seed=24)
    path = tmp_path / "unregistered.ptx"
    write_ptx(path, scan_set)
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path), register_method='MARKERS',
                                                marker_radius=RADIUS, write_report=True) == {'FINISHED'}
    report = json.loads((tmp_path / "unregistered.ptx.registration.json").read_text())
    assert report["method"] == "markers" and len(report["stations"]) == 2
    stations = sorted((o for o in bpy.context.scene.objects if "scanreel_pose" in o), key=lambda o: o.name)
    pose = np.array(stations[1]["scanreel_pose"]).reshape(4, 4)
    # the imported pose is the truth (identity): the file's wrong pose was corrected
    assert np.abs(pose - np.eye(4)).max() < 0.002


def test_import_option_failure_imports_as_the_file_says(clean_scene, tmp_path):
    bpy = clean_scene
    from addon.formats.ptx import write_ptx

    scan_set, error = two_stations(seed=25, markers=MARKERS[:0])
    path = tmp_path / "plain.ptx"
    write_ptx(path, scan_set)
    assert bpy.ops.import_scene.scanreel_points(filepath=str(path), register_method='MARKERS',
                                                marker_radius=RADIUS) == {'FINISHED'}
    stations = sorted((o for o in bpy.context.scene.objects if "scanreel_pose" in o), key=lambda o: o.name)
    assert np.allclose(np.array(stations[1]["scanreel_pose"]).reshape(4, 4), error, atol=1e-6)


def test_film_inputs_register_with_movie_options(clean_scene, tmp_path):
    bpy = clean_scene
    from addon.blender.film.inputs import load_inputs
    from addon.formats.ptx import write_ptx
    from render.movie import build_parser, options_from_args

    scan_set, error = two_stations(seed=26)
    path = tmp_path / "site.ptx"
    write_ptx(path, scan_set)
    args = build_parser().parse_args(["--input", str(path), "--register", "markers", "--marker-radius",
                                      str(RADIUS), "--mode", "points", "--register-report"])
    options = options_from_args(args)
    assert (options.register, options.marker_radius, options.register_report) == ("markers", RADIUS, True)
    load_inputs([path], options, progress=lambda s: None)
    stations = sorted((o for o in bpy.context.scene.objects if "scanreel_pose" in o), key=lambda o: o.name)
    assert np.abs(np.array(stations[1]["scanreel_pose"]).reshape(4, 4) - np.eye(4)).max() < 0.002
    assert (tmp_path / "site.ptx.registration.json").is_file()
    # without targets the film stops with the finding, before any object is made
    bare, _ = two_stations(seed=27, markers=MARKERS[:0])
    write_ptx(tmp_path / "bare.ptx", bare)
    from addon.blender.film.options import FilmError
    with pytest.raises(FilmError, match="not registered: .*no targets found"):
        load_inputs([tmp_path / "bare.ptx"], options, progress=lambda s: None)
