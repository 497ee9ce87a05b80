"""Film scene hygiene, device choice, output rules and generated shots, on the real bpy module."""

import json
import types

import numpy as np
import pytest

from test_film import OFFSET, id_counts, path_doc, scan_mesh, scan_points


@pytest.fixture
def path_file(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(json.dumps(path_doc(frame_end=2), indent=2))
    return p


def _options(film, **kw):
    return film.FilmOptions(resolution=(32, 18), samples=1, **kw)


@pytest.mark.smoke
def test_second_setup_adds_nothing(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film
    from addon.core import camera_path as cp

    scan_points(bpy), scan_mesh(bpy)
    path = cp.read_path(path_file)
    film.build_film_scene(bpy.context.scene, path, _options(film))
    first = id_counts(bpy)
    names = {k: sorted(x.name for x in getattr(bpy.data, k)) for k in ("objects", "lights", "worlds", "materials")}
    film.build_film_scene(bpy.context.scene, path, _options(film))
    assert id_counts(bpy) == first
    assert {k: sorted(x.name for x in getattr(bpy.data, k)) for k in names} == names
    assert not any(".00" in n for v in names.values() for n in v)


def test_setup_leaves_the_users_meshes_and_hidden_scans_alone(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film
    from addon.blender.mesh_bridge import new_mesh, new_object
    from addon.core import camera_path as cp

    scan_points(bpy)
    hidden = scan_mesh(bpy)                   # as Triangulate's Hide Scan leaves a scan
    hidden.hide_set(True)
    hidden.hide_render = True
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    mine = new_object("my mesh", new_mesh("my mesh", pos, np.array([[0, 1, 2]]), {}))
    mine.data.polygons[0].use_smooth = False
    fs = film.build_film_scene(bpy.context.scene, cp.read_path(path_file), _options(film))
    assert (fs.n_points_objects, fs.n_mesh_objects) == (1, 0)
    assert hidden.hide_render and hidden.hide_get()
    assert not mine.data.polygons[0].use_smooth and len(mine.data.materials) == 0
    assert not mine.hide_render


def test_render_film_restores_the_render_settings(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    scene = bpy.context.scene
    settings = scene.scanreel.film
    settings.camera_path = str(path_file)
    settings.resolution_x, settings.resolution_y, settings.samples = 32, 18, 1
    settings.output = str(tmp_path / "frames")
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}      # undoable; Render Film is not
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = 222, 111
    scene.render.image_settings.file_format = 'JPEG'
    assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
    assert len(list((tmp_path / "frames").glob("frame_*.png"))) == 2
    assert (scene.render.engine, scene.render.resolution_x, scene.render.resolution_y) == \
        ('BLENDER_WORKBENCH', 222, 111)
    assert scene.render.image_settings.file_format == 'JPEG'


def test_frame_range_from_the_panel(clean_scene, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    p = tmp_path / "long.json"
    p.write_text(json.dumps(path_doc(frame_end=30)))
    settings = bpy.context.scene.scanreel.film
    settings.camera_path = str(p)
    settings.resolution_x, settings.resolution_y, settings.samples = 32, 18, 1
    settings.output = str(tmp_path / "frames")
    settings.use_frame_range, settings.frame_start, settings.frame_end = True, 5, 6
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}
    assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
    assert sorted(f.name for f in (tmp_path / "frames").glob("frame_*.png")) == \
        ["frame_0005.png", "frame_0006.png"]


def test_unsaved_file_and_relative_output_is_a_clear_error(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    from addon.blender import film

    assert not bpy.data.filepath
    with pytest.raises(film.FilmError, match="not saved yet"):
        film.output_folder("//film")
    assert film.output_folder(str(tmp_path / "out")) == (tmp_path / "out").resolve()
    scan_points(bpy)
    settings = bpy.context.scene.scanreel.film
    settings.camera_path = str(path_file)
    settings.output = "//film"
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.render.scanreel_film_render()
    blend = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    assert film.output_folder("//film") == (tmp_path / "film").resolve()
    assert film.user_folder(bpy.context.scene, "camera_paths") == tmp_path / "camera_paths"


def test_device_choice_logic():
    from addon.blender.film import FilmError, choose_backend

    none = {b: 0 for b in ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI")}
    assert choose_backend("AUTO", "NONE", none) is None
    assert choose_backend("CPU", "OPTIX", {**none, "OPTIX": 1}) is None
    assert choose_backend("AUTO", "NONE", {**none, "CUDA": 1, "OPTIX": 1}) == "OPTIX"
    assert choose_backend("AUTO", "CUDA", {**none, "CUDA": 1, "OPTIX": 1}) == "CUDA"   # the user's choice
    assert choose_backend("AUTO", "HIP", {**none, "METAL": 2}) == "METAL"              # configured but absent
    assert choose_backend("gpu", "NONE", {**none, "ONEAPI": 1}) == "ONEAPI"
    with pytest.raises(FilmError, match="no Cycles GPU"):
        choose_backend("GPU", "NONE", none)
    with pytest.raises(FilmError, match="no OPTIX device found.*CUDA"):
        choose_backend("OPTIX", "NONE", {**none, "CUDA": 1})
    with pytest.raises(FilmError, match="device must be"):
        choose_backend("TPU", "NONE", none)


@pytest.mark.smoke
def test_device_selection_through_the_preferences(clean_scene):
    """No GPU on the test machines: AUTO must land on the CPU, through Blender's real API."""
    bpy = clean_scene
    from addon.blender import film

    scene = bpy.context.scene
    prefs = film.cycles_preferences()
    assert prefs is not None
    counts = film.available_backends(prefs)
    assert set(counts) == set(film.GPU_BACKENDS)
    backend = film.select_cycles_device(scene, "AUTO")
    if not any(counts.values()):
        assert backend is None and scene.cycles.device == 'CPU'
        with pytest.raises(film.FilmError):
            film.select_cycles_device(scene, "GPU")
    else:
        assert backend in film.GPU_BACKENDS and scene.cycles.device == 'GPU'
        assert prefs.compute_device_type == backend
        assert any(d.use for d in prefs.get_devices_for_type(backend))
    assert film.select_cycles_device(scene, "CPU") is None and scene.cycles.device == 'CPU'
    film.configure_render(scene, film.FilmOptions(device="CPU"), 24)
    assert scene.cycles.device == 'CPU'


def test_frame_scan_operator_and_load_path_warning(clean_scene, tmp_path, monkeypatch):
    bpy = clean_scene
    monkeypatch.setenv("SCANREEL_CACHE", str(tmp_path / "cache"))
    from addon.core import camera_path as cp

    obj = scan_points(bpy, spacing=0.002)            # a 13 cm object: a turntable
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.scanreel_frame_scan() == {'FINISHED'}
    settings = bpy.context.scene.scanreel.film
    saved = cp.read_path(settings.camera_path)
    assert saved.name == "Turntable" and str(tmp_path / "cache") in settings.camera_path
    cam = bpy.context.scene.camera
    assert cam is not None and cam.animation_data is not None
    # the theatre's aisle walk is nowhere near this object: Load Path says so
    from addon.blender.ops_film import path_fit_warning
    from addon.blender.film import CAMERA_PATHS_DIR
    warning = path_fit_warning(bpy.context.scene, cp.read_path(CAMERA_PATHS_DIR / "aisle_walk.json"))
    assert "outside the scan's bounds" in warning
    assert path_fit_warning(bpy.context.scene, saved) == ""


def test_relative_v2_path_keys_the_camera_on_the_scan(clean_scene, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    doc = {"scanreel_camera_path": 2, "space": "bounds", "frame_start": 1, "frame_end": 2, "keyframes": [
        {"frame": 1, "location": [0.0, 0.0, 1.0], "look_at": [0.5, 0.5, 0.0]},
        {"frame": 2, "location": [1.0, 1.0, 1.0], "look_at": [0.5, 0.5, 0.0]}]}
    p = tmp_path / "rel.json"
    p.write_text(json.dumps(doc))
    assert bpy.ops.object.scanreel_camera_path_load(filepath=str(p)) == {'FINISHED'}
    scene = bpy.context.scene
    scene.frame_set(1)
    obj = bpy.data.objects["scan"]
    lo = np.array([list(c) for c in obj.bound_box]).min(0)
    np.testing.assert_allclose(np.array(scene.camera.matrix_world.translation)[:2], lo[:2], atol=1e-3)


def test_follow_path_camera_exports_like_a_keyed_one(clean_scene, tmp_path):
    bpy = clean_scene
    from addon.core import camera_path as cp

    scene = bpy.context.scene
    curve = bpy.data.curves.new("track", 'CURVE')
    spline = curve.splines.new('POLY')
    spline.points.add(1)
    spline.points[0].co = (0, 0, 1, 1)
    spline.points[1].co = (10, 0, 1, 1)
    curve.use_path = True
    curve.path_duration = 10
    track = bpy.data.objects.new("track", curve)
    scene.collection.objects.link(track)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    c = cam.constraints.new('FOLLOW_PATH')
    c.target = track
    c.use_curve_follow = False
    curve.eval_time = 0
    fc = curve.animation_data_create()
    curve.keyframe_insert("eval_time", frame=1)
    curve.eval_time = 10
    curve.keyframe_insert("eval_time", frame=11)
    scene.frame_start, scene.frame_end = 1, 11
    bpy.context.view_layer.objects.active = cam
    out = tmp_path / "follow.json"
    assert bpy.ops.object.scanreel_camera_path_export(filepath=str(out)) == {'FINISHED'}
    path = cp.read_path(out)
    s = cp.sample_path(path)
    np.testing.assert_allclose(s.locations[0], [0, 0, 1], atol=1e-4)
    np.testing.assert_allclose(s.locations[-1], [10, 0, 1], atol=1e-4)
    assert np.ptp(s.locations[:, 0]) > 9.9


def test_set_up_film_without_a_path_generates_one(clean_scene, tmp_path, monkeypatch):
    bpy = clean_scene
    monkeypatch.setenv("SCANREEL_CACHE", str(tmp_path / "cache"))
    from addon.core import camera_path as cp

    scan_points(bpy, spacing=0.002)
    settings = bpy.context.scene.scanreel.film
    settings.camera_path = ""
    settings.resolution_x, settings.resolution_y, settings.samples = 32, 18, 1
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}
    assert cp.read_path(settings.camera_path).name == "Turntable"
    assert bpy.context.scene.camera.animation_data is not None
