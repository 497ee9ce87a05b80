"""Film scene building and the Film panel's operators, on the real bpy module.

Camera keys written in bulk must evaluate to exactly the core's samples (4.2 legacy actions and
5.x layered actions alike); export must round-trip; scene building must make what it promises
and leave nothing behind when it fails.
"""

import json
import math
import types

import numpy as np
import pytest

from addon.core import camera_path as cp
from addon.core.rotation import quaternions_to_matrices

OFFSET = (500.0, -200.0, 10.0)


def path_doc(**extra):
    o = np.array(OFFSET)
    d = {"scanreel_camera_path": 1, "name": "t", "fps": 25, "frame_start": 1, "frame_end": 30,
         "fstop": 2.8, "keyframes": [
             {"frame": 1, "location": (o + [0, -5, 1.5]).tolist(), "look_at": (o + [0, 0, 1]).tolist(), "lens": 30},
             {"frame": 15, "location": (o + [5, 0, 2]).tolist(), "look_at": (o + [0, 0, 1]).tolist()},
             {"frame": 30, "location": (o + [0, 5, 3]).tolist(), "look_at": (o + [0, 0, 0.5]).tolist(), "lens": 50},
         ]}
    d.update(extra)
    return d


@pytest.fixture
def path_file(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(json.dumps(path_doc(), indent=2))
    return p


def scan_points(bpy, n=4000, spacing=0.05, name="scan"):
    """A vertex-only scan object: a flat grid with colours and intensity, recentred by OFFSET."""
    from addon.blender.mesh_bridge import new_mesh, new_object

    side = int(math.sqrt(n))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) * spacing
    pos = np.column_stack([g - g.mean(0), np.zeros(len(g))])
    rng = np.random.default_rng(0)
    mesh = new_mesh(name, pos, None, {"Col": rng.integers(0, 255, (len(pos), 3)).astype(np.uint8),
                                      "intensity": rng.uniform(0, 1, len(pos)).astype(np.float32)})
    obj = new_object(name, mesh)
    obj["scanreel_offset"] = list(OFFSET)
    return obj


def scan_mesh(bpy):
    from addon.blender.mesh_bridge import new_mesh, new_object

    pos = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0], [0, 0, 2]], float)
    tris = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    mesh = new_mesh("surface", pos, tris, {"Col": np.full((5, 3), 200, np.uint8)})
    obj = new_object("surface", mesh)
    obj["scanreel_offset"] = list(OFFSET)
    return obj


def id_counts(bpy):
    return {k: len(getattr(bpy.data, k)) for k in
            ("objects", "cameras", "actions", "lights", "worlds", "materials", "node_groups", "images")}


# --------------------------------------------------------------------------- camera keys

@pytest.mark.smoke
def test_load_path_operator_keys_camera_exactly(clean_scene, path_file):
    bpy = clean_scene
    scan_points(bpy)
    assert bpy.ops.object.scanreel_camera_path_load(filepath=str(path_file)) == {'FINISHED'}
    scene = bpy.context.scene
    cam = scene.camera
    assert cam is not None and cam.type == 'CAMERA'
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (1, 30, 25)
    samples = cp.sample_path(cp.read_path(path_file))
    from addon.blender.camera_bridge import iter_fcurves
    paths = {(fc.data_path, fc.array_index) for fc in iter_fcurves(cam)}
    assert {("location", i) for i in range(3)} | {("rotation_quaternion", i) for i in range(4)} <= paths
    assert all(len(fc.keyframe_points) == 30 for fc in iter_fcurves(cam))
    assert {fc.data_path for fc in iter_fcurves(cam.data)} == {"lens", "dof.focus_distance", "dof.aperture_fstop"}
    assert cam.data.dof.use_dof
    for frame in (1, 8, 15, 23, 30):
        scene.frame_set(frame)
        i = frame - 1
        mw = np.array(cam.matrix_world)
        np.testing.assert_allclose(mw[:3, 3] + OFFSET, samples.locations[i], atol=2e-4)
        view = -mw[:3, 2]
        want = -quaternions_to_matrices(samples.rotations[i:i + 1])[0][:, 2]
        assert view @ want > 1 - 1e-6
        assert cam.data.lens == pytest.approx(samples.lens[i], rel=1e-5)
        assert cam.data.dof.focus_distance == pytest.approx(samples.focus_distance[i], rel=1e-4)
    assert bpy.context.scene.scanreel.film.camera_path == str(path_file)


def test_reloading_replaces_keys(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    bpy.ops.object.scanreel_camera_path_load(filepath=str(path_file))
    shorter = tmp_path / "short.json"
    shorter.write_text(json.dumps(path_doc(frame_end=10)))
    bpy.ops.object.scanreel_camera_path_load(filepath=str(shorter))
    from addon.blender.camera_bridge import iter_fcurves
    assert len(bpy.data.cameras) == 1 and len(bpy.data.actions) == 2       # object + camera data
    assert all(len(fc.keyframe_points) == 10 for fc in iter_fcurves(bpy.context.scene.camera))


def test_export_round_trip(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    bpy.ops.object.scanreel_camera_path_load(filepath=str(path_file))
    cam = bpy.context.scene.camera
    bpy.context.view_layer.objects.active = cam
    out = tmp_path / "exported.json"
    assert bpy.ops.object.scanreel_camera_path_export(filepath=str(out)) == {'FINISHED'}
    exported = cp.read_path(out)           # valid per our own reader
    assert exported.fps == 25 and len(exported.keyframes) == 30
    a = cp.sample_path(cp.read_path(path_file))
    b = cp.sample_path(exported)
    np.testing.assert_allclose(b.locations, a.locations, atol=2e-4)       # common frame again
    assert np.abs(np.einsum("ij,ij->i", a.rotations, b.rotations)).min() > 1 - 1e-6
    np.testing.assert_allclose(b.lens, a.lens, rtol=1e-5)
    np.testing.assert_allclose(b.fstop, 2.8, rtol=1e-5)


def test_export_needs_a_camera(clean_scene, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    bpy.context.view_layer.objects.active = bpy.data.objects["scan"]
    with pytest.raises(RuntimeError, match="not a camera"):
        bpy.ops.object.scanreel_camera_path_export(filepath=str(tmp_path / "x.json"))


def test_bad_path_is_reported_and_changes_nothing(clean_scene, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    bad = tmp_path / "bad.json"
    doc = path_doc()
    doc["keyframes"][2]["lens"] = -4
    bad.write_text(json.dumps(doc, indent=2))
    before = id_counts(bpy)
    with pytest.raises(RuntimeError, match=r"bad\.json, line \d+: keyframes\[2\]\.lens must be > 0"):
        bpy.ops.object.scanreel_camera_path_load(filepath=str(bad))
    assert id_counts(bpy) == before and bpy.context.scene.camera is None


# --------------------------------------------------------------------------- scene building

@pytest.mark.smoke
def test_build_film_scene(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film, scan_objects

    pts, surf = scan_points(bpy, spacing=0.05), scan_mesh(bpy)
    options = film.FilmOptions(resolution=(64, 36), samples=4, mode="both", format="exr")
    fs = film.build_film_scene(bpy.context.scene, cp.read_path(path_file), options)
    scene = bpy.context.scene
    assert (fs.n_points_objects, fs.n_mesh_objects) == (1, 1)
    # Points: a Geometry Nodes point cloud whose radius follows the 5 cm spacing.
    mod = pts.modifiers["ScanReel Points"]
    assert mod.type == 'NODES' and mod.node_group.name == scan_objects.POINTS_GROUP
    radius = mod[scan_objects.socket_id(mod.node_group, "Radius")]
    assert radius == pytest.approx(0.6 * 0.05, rel=0.3)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = pts.evaluated_get(dg)
    if hasattr(ev, "evaluated_geometry"):                  # 5.0: really points
        assert "4" in str(ev.evaluated_geometry()) or "point" in str(ev.evaluated_geometry()).lower()
    mat = mod[scan_objects.socket_id(mod.node_group, "Material")]
    assert mat.name == "ScanReel Scan Col Intensity"
    attrs = {n.attribute_name for n in mat.node_tree.nodes if n.type == 'ATTRIBUTE'}
    assert attrs == {"Col", "intensity"}
    assert any(n.type == 'BSDF_PRINCIPLED' for n in mat.node_tree.nodes)
    # Mesh: smooth shaded, scan material.
    smooth = np.zeros(len(surf.data.polygons), bool)
    surf.data.polygons.foreach_get("use_smooth", smooth)
    assert smooth.all() and surf.data.materials[0].name == "ScanReel Scan Col"
    # Light, world, colour management, render settings.
    kinds = sorted(o.data.type for o in fs.lights)
    assert "SUN" in kinds and "AREA" in kinds
    assert any(n.type == 'TEX_SKY' for n in scene.world.node_tree.nodes)
    assert scene.view_settings.view_transform == 'AgX'
    assert scene.render.engine == 'CYCLES' and scene.cycles.samples == 4
    assert scene.render.image_settings.file_format == 'OPEN_EXR_MULTILAYER'
    assert scene.view_layers[0].use_pass_z and scene.view_layers[0].use_pass_normal
    assert scene.camera.data.dof.use_dof
    assert scene.camera.data.clip_end >= 100


def test_mode_hides_the_other_kind(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film

    pts, surf = scan_points(bpy), scan_mesh(bpy)
    film.build_film_scene(bpy.context.scene, cp.read_path(path_file),
                          film.FilmOptions(mode="mesh", resolution=(32, 18), samples=1))
    assert pts.hide_render and not surf.hide_render
    assert "ScanReel Points" not in pts.modifiers


def test_failed_setup_leaves_no_datablocks(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    from addon.blender import film

    scan_points(bpy)
    before = id_counts(bpy)
    broken = tmp_path / "broken.exr"
    broken.write_bytes(b"not an exr")
    options = film.FilmOptions(environment=broken, resolution=(32, 18), samples=1)
    with pytest.raises(Exception):
        film.build_film_scene(bpy.context.scene, cp.read_path(path_file), options)
    after = id_counts(bpy)
    assert after == before, (before, after)


def test_environment_map_lights_the_world(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    OpenEXR = pytest.importorskip("OpenEXR")
    from addon.blender import film

    env = tmp_path / "env.exr"
    px = np.ones((16, 32, 3), np.float32) * np.linspace(0.2, 2.0, 16, dtype=np.float32)[:, None, None]
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"RGB": px}) as f:
        f.write(str(env))
    scan_points(bpy)
    film.build_film_scene(bpy.context.scene, cp.read_path(path_file),
                          film.FilmOptions(environment=env, resolution=(32, 18), samples=1))
    nodes = bpy.context.scene.world.node_tree.nodes
    tex = next(n for n in nodes if n.type == 'TEX_ENVIRONMENT')
    assert tex.image.filepath and tex.image.size[0] == 32


def test_no_scan_objects_is_a_clear_error(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film

    with pytest.raises(film.FilmError, match="no scan points or meshes"):
        film.build_film_scene(bpy.context.scene, cp.read_path(path_file), film.FilmOptions())


def test_exr_matrices_follow_openexr_conventions(clean_scene, path_file):
    bpy = clean_scene
    from addon.blender import film

    scan_points(bpy)
    scene = bpy.context.scene
    film.build_film_scene(scene, cp.read_path(path_file), film.FilmOptions(resolution=(64, 36)))
    scene.frame_set(15)
    w2c, w2ndc = film.exr_camera_matrices(scene, scene.camera)
    assert w2c.flags["C_CONTIGUOUS"] and w2c.dtype == np.float32
    target = np.array([0.0, 0.0, 1.0, 1.0])          # the look-at point (Blender frame)
    cam = target @ w2c                                # Imath: row vector times matrix
    assert cam[2] > 0 and abs(cam[0]) < 1e-4 and abs(cam[1]) < 1e-4
    ndc = target @ w2ndc
    np.testing.assert_allclose(ndc[:2] / ndc[3], [0.5, 0.5], atol=1e-5)


# --------------------------------------------------------------------------- panel

def test_film_panel_draws_settings_and_operators(blender):
    import bpy

    calls = []

    class Rec:
        def __init__(self, kind="layout"):
            self.kind = kind

        def __getattr__(self, name):
            def call(*a, **k):
                calls.append((name, a, k))
                return Rec(name) if name in {"row", "column", "box", "split"} else types.SimpleNamespace()
            return call

        def __setattr__(self, name, value):
            object.__setattr__(self, name, value)

    bpy.types.VIEW3D_PT_scanreel_film.draw(types.SimpleNamespace(layout=Rec()), bpy.context)
    ops = {a[0] for name, a, k in calls if name == "operator"}
    assert ops == {"object.scanreel_camera_path_load", "object.scanreel_camera_path_export",
                   "object.scanreel_frame_scan", "render.scanreel_film_setup", "render.scanreel_film_render"}
    props = {a[1] for name, a, k in calls if name == "prop"}
    assert {"camera_path", "engine", "device", "samples", "file_format", "mode", "environment", "shot",
            "use_frame_range", "frame_start", "frame_end"} <= props


def test_setup_operator_needs_a_path(clean_scene):
    bpy = clean_scene
    bpy.context.scene.scanreel.film.camera_path = ""
    with pytest.raises(RuntimeError, match="camera path file or import a scan"):
        bpy.ops.render.scanreel_film_setup()


def test_setup_and_render_operators(clean_scene, path_file, tmp_path):
    bpy = clean_scene
    scan_points(bpy)
    settings = bpy.context.scene.scanreel.film
    settings.camera_path = str(path_file)
    settings.resolution_x, settings.resolution_y, settings.samples = 32, 18, 2
    settings.output = str(tmp_path / "frames")
    settings.sun_strength = 0.0
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}
    bpy.context.scene.frame_end = 2
    short = tmp_path / "short.json"
    short.write_text(json.dumps(path_doc(frame_end=2)))
    settings.camera_path = str(short)
    assert bpy.ops.render.scanreel_film_render() == {'FINISHED'}
    frames = sorted(p.name for p in (tmp_path / "frames").glob("frame_*.png"))
    assert frames == ["frame_0001.png", "frame_0002.png"]


def test_render_operator_modal_renders_a_frame_per_tick_and_stops_on_esc(clean_scene, path_file, tmp_path):
    """modal() never runs headless (no event loop), so drive it by hand as Blender would."""
    bpy = clean_scene
    scan_points(bpy)
    settings = bpy.context.scene.scanreel.film
    settings.resolution_x, settings.resolution_y, settings.samples = 32, 18, 2
    settings.output = str(tmp_path / "frames")
    settings.sun_strength = 0.0
    short = tmp_path / "short.json"
    short.write_text(json.dumps(path_doc(frame_end=3)))
    settings.camera_path = str(short)
    assert bpy.ops.render.scanreel_film_setup() == {'FINISHED'}
    op_class = bpy.types.RENDER_OT_scanreel_film_render
    messages = []

    class FakeOperator:
        _timer = None
        _saved = []
        _plan = op_class._plan
        _end = op_class._end

        def report(self, kind, text):
            messages.append((kind, text))

    def start():
        op = FakeOperator()
        op._path, op._options, op._out_dir, frames = op._plan(bpy.context)
        op._todo, op._n_frames, op._rendered = list(frames), len(frames), []
        return op

    tick = types.SimpleNamespace(type='TIMER')
    op = start()
    assert op_class.modal(op, bpy.context, tick) == {'RUNNING_MODAL'}
    assert op_class.modal(op, bpy.context, types.SimpleNamespace(type='ESC')) == {'CANCELLED'}
    assert sorted(p.name for p in (tmp_path / "frames").glob("frame_*.png")) == ["frame_0001.png"]
    assert "2 left" in messages[-1][1]

    op = start()                                   # resumes: frame 1 is skipped, 2 and 3 rendered
    results = [op_class.modal(op, bpy.context, tick) for _ in range(3)]
    assert results == [{'RUNNING_MODAL'}, {'RUNNING_MODAL'}, {'FINISHED'}]
    assert sorted(p.name for p in (tmp_path / "frames").glob("frame_*.png")) == [
        "frame_0001.png", "frame_0002.png", "frame_0003.png"]
    assert (tmp_path / "frames" / "contact_sheet.png").is_file()
    assert messages[-1] == ({'INFO'}, f"2 frames rendered, 1 skipped into {tmp_path / 'frames'}")


def test_film_inputs_turn_the_up_axis_of_scans_and_meshes(clean_scene, shared_data):
    # the Stanford bunny is Y-up: a film of it must not orbit it lying on its side
    bpy = clean_scene
    from addon.blender import mesh_bridge
    from addon.blender.film.inputs import load_inputs
    from addon.formats import read
    from render.movie import build_parser, options_from_args

    conf = shared_data / "stanford-bunny-range" / "bun.conf"
    options = options_from_args(build_parser().parse_args(["--input", str(conf), "--mode", "points"]))
    assert options.up_axis == "auto"
    made = load_inputs([conf], options, progress=lambda s: None)
    points = np.concatenate([mesh_bridge.mesh_positions(o.data) + np.array(o["scanreel_offset"])
                             for o in made if o.type == 'MESH'])
    raw = read(conf).positions
    # auto: the stations turn about the file's Y, so Y is up now (z extent = the file's y extent)
    assert np.ptp(points[:, 2]) == pytest.approx(np.ptp(raw[:, 1]), rel=1e-5)
    # a mesh goes through Blender's importer, turned the same way when the axis is given
    mesh_file = shared_data / "stanford-bunny-mesh" / "bun_zipper_res4.ply"
    options = options_from_args(build_parser().parse_args(["--input", str(mesh_file), "--up-axis", "y"]))
    (obj,) = load_inputs([mesh_file], options, progress=lambda s: None)
    got = np.array([obj.matrix_world @ v.co for v in obj.data.vertices])
    mesh = read(mesh_file).positions
    np.testing.assert_allclose(np.sort(got[:, 2]), np.sort(mesh[:, 1]), atol=1e-5)
    np.testing.assert_allclose(np.sort(got[:, 1]), np.sort(-mesh[:, 2]), atol=1e-5)
    # and by default (auto) it is stood on the base it rests on: the same as --up-axis y
    bpy.data.objects.remove(obj)
    options = options_from_args(build_parser().parse_args(["--input", str(mesh_file)]))
    (obj,) = load_inputs([mesh_file], options, progress=lambda s: None)
    assert obj["scanreel_up_axis"] == "Y"
    standing = np.array([obj.matrix_world @ v.co for v in obj.data.vertices])
    np.testing.assert_allclose(standing, got, atol=1e-5)
    from addon.blender.film.options import FilmError, FilmOptions
    with pytest.raises(FilmError, match="up axis"):
        FilmOptions(up_axis="up").validate()
