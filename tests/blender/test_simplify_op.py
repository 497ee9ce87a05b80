"""The Simplify operator and panel on the real bpy module: attributes kept, errors leave the mesh
as it was, the modal path works step by step (and first compiles the kernels in a thread when
they are cold), Undo and Redo."""

import threading
import types

import numpy as np
import pytest

from tests.meshes import grid


def waves(x, y):
    return 0.08 * np.sin(2.5 * np.pi * x) * np.cos(2.0 * np.pi * y)


def scan_mesh(bpy, k=31, name="scan"):
    """A meshed scan object with Col, intensity and the importer's custom properties."""
    from addon.blender.mesh_bridge import new_mesh, new_object

    positions, triangles = grid(k, waves)
    colors = np.where((positions[:, 0] < 0.5)[:, None], [[220, 40, 40]], [[40, 40, 220]])
    intensity = (positions[:, 1] / positions[:, 1].max()).astype(np.float32)
    mesh = new_mesh(name, positions, triangles,
                    {"Col": colors.astype(np.uint8), "intensity": intensity,
                     "grid_index": np.arange(len(positions), dtype=np.int32)})
    mat = bpy.data.materials.new("scan_mat")
    mesh.materials.append(mat)
    obj = new_object(name, mesh)
    obj["scanreel_offset"] = (500.0, -200.0, 10.0)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj, positions, triangles, colors, intensity


def snapshot(mesh):
    from addon.blender.mesh_bridge import mesh_positions, mesh_triangles
    return mesh.name, mesh_positions(mesh).copy(), mesh_triangles(mesh)[0].copy()


@pytest.mark.smoke
def test_registered(clean_scene):
    bpy = clean_scene
    assert hasattr(bpy.types, "OBJECT_OT_scanreel_simplify")
    assert bpy.types.VIEW3D_PT_scanreel_simplify.bl_parent_id == "VIEW3D_PT_scanreel"
    settings = bpy.context.scene.scanreel.simplify
    assert settings.method == 'QUADRIC' and settings.target_ratio == pytest.approx(0.1)
    items = {i.identifier for i in settings.bl_rna.properties["method"].enum_items}
    assert items == {'QUADRIC', 'MELAX', 'RANDOM'}


@pytest.mark.smoke
def test_simplify_keeps_attributes_and_properties(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import get_point_attribute, mesh_positions, mesh_triangles

    obj, positions, triangles, colors, intensity = scan_mesh(bpy)
    n_meshes = len(bpy.data.meshes)
    result = bpy.ops.object.scanreel_simplify(method='QUADRIC', target_mode='RATIO',
                                              target_ratio=0.1)
    assert result == {'FINISHED'}
    mesh = obj.data
    assert mesh.name == "scan" and len(bpy.data.meshes) == n_meshes  # swapped, no orphan
    out_t, _ = mesh_triangles(mesh)
    assert abs(len(out_t) - round(0.1 * len(triangles))) <= 1
    assert not mesh.validate()
    # attributes follow birth_vertex: every vertex carries the values of an input vertex
    birth = get_point_attribute(mesh, "grid_index")
    out_p = mesh_positions(mesh)
    np.testing.assert_array_equal(get_point_attribute(mesh, "Col"), colors[birth].astype(np.uint8))
    np.testing.assert_allclose(get_point_attribute(mesh, "intensity"), intensity[birth])
    assert np.abs(out_p - positions[birth]).max() < 0.1
    assert mesh.color_attributes.active_color.name == "Col"
    assert tuple(obj["scanreel_offset"]) == (500.0, -200.0, 10.0)
    assert mesh.materials[0].name == "scan_mat"


def group_weights(obj, name):
    """{grid_index: weight} of the vertices in vertex group ``name``."""
    from addon.blender.mesh_bridge import get_point_attribute

    index = obj.vertex_groups[name].index
    birth = get_point_attribute(obj.data, "grid_index")
    return {int(birth[v.index]): e.weight for v in obj.data.vertices for e in v.groups
            if e.group == index}


@pytest.mark.smoke
def test_vertex_groups_follow_and_the_lock_group_stays(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import get_point_attribute, mesh_positions

    obj, positions, triangles, *_ = scan_mesh(bpy)
    paint = obj.vertex_groups.new(name="Paint")
    for i in range(0, len(positions), 2):   # half the vertices, seven distinct weights
        paint.add([i], (i % 7) / 6.0, 'REPLACE')
    keep = obj.vertex_groups.new(name="Keep")
    diagonal = np.arange(0, len(positions), 32)              # (i, i) on the 31 x 31 grid
    keep.add(diagonal.tolist(), 1.0, 'REPLACE')
    keep.add([5, 6, 7], 0.3, 'REPLACE')                     # below LOCK_WEIGHT: free
    paint.lock_weight = True
    obj.vertex_groups.active_index = paint.index
    stored = mesh_positions(obj.data).copy()                # float32 in Blender
    assert bpy.ops.object.scanreel_simplify(target_ratio=0.05, lock_group="Keep") \
        == {'FINISHED'}
    birth = get_point_attribute(obj.data, "grid_index")
    assert len(obj.data.polygons) < 0.2 * len(triangles)
    # every locked vertex is still there, exactly where it was
    where = {int(b): i for i, b in enumerate(birth)}
    assert set(diagonal) <= set(where)
    out_p = mesh_positions(obj.data)
    np.testing.assert_array_equal(out_p[[where[i] for i in diagonal]], stored[diagonal])
    # the weights of both groups follow birth_vertex; vertices outside a group stay outside
    painted = group_weights(obj, "Paint")
    assert painted and set(painted) == {int(b) for b in birth if b % 2 == 0}
    for i, weight in painted.items():
        assert weight == pytest.approx((i % 7) / 6.0)
    kept = group_weights(obj, "Keep")
    assert set(diagonal) <= set(kept) and all(kept[i] == 1.0 for i in diagonal)
    assert set(kept) <= set(diagonal) | {5, 6, 7}
    assert [g.name for g in obj.vertex_groups] == ["Paint", "Keep"]
    assert obj.vertex_groups.active.name == "Paint" and obj.vertex_groups["Paint"].lock_weight
    assert not obj.vertex_groups["Keep"].lock_weight


def test_a_failure_while_writing_the_groups_keeps_the_old_mesh(clean_scene, monkeypatch):
    bpy = clean_scene
    from addon.blender import ops_simplify

    obj = scan_mesh(bpy, k=9)[0]
    obj.vertex_groups.new(name="Paint").add([0, 1, 2], 1.0, 'REPLACE')
    before = snapshot(obj.data)
    n_meshes = len(bpy.data.meshes)

    def fail(*args):
        raise MemoryError("out of memory")

    monkeypatch.setattr(ops_simplify, "_write_vertex_groups", fail)
    with pytest.raises(RuntimeError, match="out of memory"):
        bpy.ops.object.scanreel_simplify(target_ratio=0.5)
    assert len(bpy.data.meshes) == n_meshes and obj.data.name == before[0]
    np.testing.assert_array_equal(snapshot(obj.data)[2], before[2])
    assert [g.name for g in obj.vertex_groups] == ["Paint"]


def test_unknown_lock_group_is_an_error_and_leaves_mesh_unchanged(clean_scene):
    bpy = clean_scene
    obj = scan_mesh(bpy, k=9)[0]
    before = snapshot(obj.data)
    with pytest.raises(RuntimeError, match="no vertex group named 'Nope'"):
        bpy.ops.object.scanreel_simplify(lock_group="Nope")
    after = snapshot(obj.data)
    assert before[0] == after[0]
    np.testing.assert_array_equal(before[1], after[1])
    np.testing.assert_array_equal(before[2], after[2])


@pytest.mark.parametrize("method", ['MELAX', 'RANDOM'])
def test_other_methods_and_count(clean_scene, method):
    bpy = clean_scene
    from addon.blender.mesh_bridge import mesh_triangles

    obj, *_ = scan_mesh(bpy, k=21)
    assert bpy.ops.object.scanreel_simplify(method=method, target_mode='COUNT',
                                            target_count=200, seed=2) == {'FINISHED'}
    assert len(mesh_triangles(obj.data)[0]) <= 260
    assert not obj.data.validate()


def test_quads_are_triangulated_first(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import mesh_triangles

    bpy.ops.mesh.primitive_grid_add(x_subdivisions=20, y_subdivisions=20)
    obj = bpy.context.active_object
    n_quads = len(obj.data.polygons)
    assert bpy.ops.object.scanreel_simplify(target_mode='COUNT', target_count=n_quads // 2) \
        == {'FINISHED'}
    tris, was_triangulated = mesh_triangles(obj.data)
    assert not was_triangulated and len(tris) <= n_quads // 2 + 1


@pytest.mark.parametrize("setup, kwargs, match", [
    ("empty", {}, "no faces"),
    ("points", {}, "no faces"),
    ("grid", {"target_mode": 'COUNT', "target_count": 10_000_000}, "above the mesh's"),
])
def test_bad_input_leaves_mesh_unchanged(clean_scene, setup, kwargs, match, capsys):
    bpy = clean_scene
    from addon.blender.mesh_bridge import new_mesh, new_object

    if setup == "grid":
        obj = scan_mesh(bpy, k=9)[0]
    else:
        mesh = (bpy.data.meshes.new("pts") if setup == "empty"
                else new_mesh("pts", np.random.default_rng(0).random((50, 3))))
        obj = new_object("pts", mesh)
        bpy.context.view_layer.objects.active = obj
    before = snapshot(obj.data) if setup != "empty" else None
    n_meshes = len(bpy.data.meshes)
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.object.scanreel_simplify(**kwargs)
    assert len(bpy.data.meshes) == n_meshes
    if before is None:
        assert len(obj.data.vertices) == 0
        return
    after = snapshot(obj.data)
    assert before[0] == after[0]
    np.testing.assert_array_equal(before[1], after[1])
    np.testing.assert_array_equal(before[2], after[2])


def test_degenerate_faces_are_dropped(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import new_mesh, new_object

    positions, triangles = grid(11, waves)
    # zero-area faces: three collinear points along the first row
    triangles = np.vstack([triangles, [[0, 1, 2]]]).astype(np.int32)
    obj = new_object("deg", new_mesh("deg", positions, triangles))
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.scanreel_simplify(target_ratio=0.2) == {'FINISHED'}
    assert not obj.data.validate()


def holey_scan(bpy, k=31):
    """The scan object with five small holes (every face around five interior vertices, 6 border
    edges each) and one big hole (4 x 4 cells, 16 edges)."""
    from addon.blender.mesh_bridge import new_mesh, new_object

    positions, triangles = grid(k, waves)
    centres = [5 * k + 5, 5 * k + 20, 15 * k + 5, 24 * k + 24, 24 * k + 8]
    drop = np.isin(triangles, centres).any(axis=1)
    # cells (rows 12..15, columns 17..20): a is row * k + column, the first corner of both faces
    first = triangles[:, 0]
    drop |= (first // k >= 12) & (first // k <= 15) & (first % k >= 17) & (first % k <= 20)
    triangles = triangles[~drop]
    colors = np.where((positions[:, 0] < 0.5)[:, None], [[220, 40, 40]], [[40, 40, 220]])
    mesh = new_mesh("holey", positions, triangles,
                    {"Col": colors.astype(np.uint8),
                     "grid_index": np.arange(len(positions), dtype=np.int32)})
    obj = new_object("holey", mesh)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj, colors


def border_edges(mesh):
    from addon.blender.mesh_bridge import mesh_triangles
    t = mesh_triangles(mesh)[0].astype(np.int64)
    a, b = t.ravel(), t[:, [1, 2, 0]].ravel()
    _, counts = np.unique(np.minimum(a, b) * len(mesh.vertices) + np.maximum(a, b),
                          return_counts=True)
    assert counts.max() <= 2
    return int((counts == 1).sum())


def test_close_holes_before_simplifying(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import get_point_attribute

    borders = {}
    for close in (0, 8):
        obj, colors = holey_scan(bpy)
        assert border_edges(obj.data) == 4 * 30 + 5 * 6 + 16
        assert bpy.ops.object.scanreel_simplify(target_mode='RATIO', target_ratio=0.3,
                                                close_holes=close) == {'FINISHED'}
        mesh = obj.data
        assert not mesh.validate()
        birth = get_point_attribute(mesh, "grid_index")
        np.testing.assert_array_equal(get_point_attribute(mesh, "Col"),
                                      colors[birth].astype(np.uint8))
        assert mesh.color_attributes.active_color.name == "Col"
        borders[close] = border_edges(mesh)
        bpy.data.objects.remove(obj)
    # the five small holes are gone, the big one (16 edges) and the outline stay
    assert borders[8] < borders[0]
    assert borders[0] - borders[8] >= 5 * 3


def test_close_holes_report(clean_scene):
    bpy = clean_scene
    from addon.blender import ops_simplify

    holey_scan(bpy)
    reports = []
    op = modal_op(reports, target_ratio=0.5, close_holes=8)
    ops_simplify._prepare(op, bpy.context)
    while not op._simplifier.step():
        pass
    ops_simplify._apply(op, bpy.context)
    assert op._simplifier.n_closed == 5
    assert reports[-1][0] == {'INFO'} and "(5 holes closed)" in reports[-1][1]


def run_to_the_end(op, bpy):
    """Prepare, step to the end and apply the modal run of ``op`` (a :func:`modal_op`)."""
    from addon.blender import ops_simplify

    ops_simplify._prepare(op, bpy.context)
    while not op._simplifier.step():
        pass
    ops_simplify._apply(op, bpy.context)


def test_small_parts_dropped_report(clean_scene):
    bpy = clean_scene
    from addon.blender.mesh_bridge import new_mesh, new_object

    positions, triangles = grid(31, waves)
    # three specks of 1 mm² above the sheet, each a part far under a result face of its own
    speck = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [0.0, 0.002, 0.0]])
    specks = [speck + (0.2 + 0.3 * k, 0.5, 1.0) for k in range(3)]
    n = len(positions)
    positions = np.concatenate([positions] + specks)
    triangles = np.concatenate([triangles, n + np.arange(9).reshape(3, 3)]).astype(np.int32)
    obj = new_object("specks", new_mesh("specks", positions, triangles, {}))
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    reports = []
    op = modal_op(reports, target_ratio=0.1, close_holes=8, use_colors=False)
    run_to_the_end(op, bpy)
    assert op._simplifier.n_parts_dropped == 3
    assert reports[-1][0] == {'INFO'} and "(3 small parts dropped)" in reports[-1][1]
    # the sheet alone: nothing dropped, nothing said
    scan_mesh(bpy, name="plain")
    reports = []
    op = modal_op(reports, target_ratio=0.1, close_holes=8)
    run_to_the_end(op, bpy)
    assert op._simplifier.n_parts_dropped == 0 and "parts dropped" not in reports[-1][1]


def test_poll_message(clean_scene):
    bpy = clean_scene
    with pytest.raises(RuntimeError, match="No active mesh"):
        bpy.ops.object.scanreel_simplify()


def test_modal_steps_then_finishes_and_cancel_keeps_mesh(clean_scene):
    """No event loop in background mode, so drive modal() by hand as the timer would."""
    bpy = clean_scene
    from addon.blender import ops_simplify
    from addon.blender.mesh_bridge import mesh_triangles

    Op = ops_simplify.OBJECT_OT_scanreel_simplify
    obj, positions, triangles, *_ = scan_mesh(bpy, k=61)
    reports = []

    old_tick = ops_simplify.TICK_SECONDS
    ops_simplify.TICK_SECONDS = 0.0  # one core step per timer event
    try:
        op = modal_op(reports)
        ops_simplify._prepare(op, bpy.context)
        op._simplifier.step(50)  # part done: a cancel now must leave the mesh untouched
        before = snapshot(obj.data)
        assert Op.modal(op, bpy.context, types.SimpleNamespace(type='ESC')) == {'CANCELLED'}
        after = snapshot(obj.data)
        np.testing.assert_array_equal(before[2], after[2])
        assert "cancelled" in reports[-1][1]

        op = modal_op(reports)
        ops_simplify._prepare(op, bpy.context)
        move = types.SimpleNamespace(type='MOUSEMOVE')
        assert Op.modal(op, bpy.context, move) == {'PASS_THROUGH'}
        results = []
        for _ in range(10_000):
            r = Op.modal(op, bpy.context, types.SimpleNamespace(type='TIMER'))
            results.append(r)
            if r != {'RUNNING_MODAL'}:
                break
        assert results[-1] == {'FINISHED'} and len(results) > 1
    finally:
        ops_simplify.TICK_SECONDS = old_tick
    assert abs(len(mesh_triangles(obj.data)[0]) - round(0.05 * len(triangles))) <= 1
    assert reports[-1][0] == {'INFO'}


def test_panel_draw(clean_scene):
    bpy = clean_scene

    class Recorder:
        def __init__(self, calls=None):
            self.calls = [] if calls is None else calls

        def __getattr__(self, name):
            def call(*a, **k):
                self.calls.append((name, a, k))
                if name in {"row", "column", "box"}:
                    return Recorder(self.calls)
                return types.SimpleNamespace()
            return call

        def __setattr__(self, name, value):
            object.__setattr__(self, name, value)

    rec = Recorder()
    bpy.types.VIEW3D_PT_scanreel_simplify.draw(types.SimpleNamespace(layout=rec), bpy.context)
    props = [a[1] for name, a, k in rec.calls if name == "prop"]
    assert {"method", "target_mode", "target_ratio", "max_error", "keep_boundary",
            "close_holes"} <= set(props)
    assert props.index("close_holes") == props.index("keep_boundary") + 1
    ops = [a[0] for name, a, k in rec.calls if name == "operator"]
    assert ops == ["object.scanreel_simplify"]


@pytest.mark.smoke
def test_undo_restores_the_mesh_and_redo_reapplies(clean_scene):
    """Ctrl+Z after a simplify gives back the full mesh, with its attributes; Ctrl+Shift+Z the
    simplified one. Background mode starts without an undo stack: ``ed.undo_push`` creates it,
    and ``ed.undo`` needs a window and screen in the context. A button in the panel calls the
    operator with an undo push; from Python that is the third positional argument."""
    bpy = clean_scene
    from addon.blender.mesh_bridge import get_point_attribute

    _, positions, triangles, colors, _ = scan_mesh(bpy)
    name, before_p, before_t = snapshot(bpy.data.objects["scan"].data)
    bpy.ops.ed.undo_push(message="scan added")
    assert bpy.ops.object.scanreel_simplify('EXEC_DEFAULT', True, target_ratio=0.1) == {'FINISHED'}
    _, after_p, after_t = snapshot(bpy.data.objects["scan"].data)
    assert len(after_t) < len(before_t) // 5
    window = bpy.context.window_manager.windows[0]
    with bpy.context.temp_override(window=window, screen=window.screen):
        assert bpy.ops.ed.undo() == {'FINISHED'}
        mesh = bpy.data.objects["scan"].data  # undo reloads the datablocks: look them up again
        got_name, got_p, got_t = snapshot(mesh)
        assert got_name == name and len(bpy.data.meshes) == 1
        np.testing.assert_array_equal(got_t, before_t)
        np.testing.assert_allclose(got_p, before_p)
        np.testing.assert_array_equal(get_point_attribute(mesh, "Col"), colors.astype(np.uint8))
        assert bpy.ops.ed.redo() == {'FINISHED'}
        _, redo_p, redo_t = snapshot(bpy.data.objects["scan"].data)
        np.testing.assert_array_equal(redo_t, after_t)
        np.testing.assert_allclose(redo_p, after_p)


def modal_op(reports, **options):
    """A stand-in for the operator instance (its properties and report) for driving modal()."""
    props = dict(method='QUADRIC', target_mode='RATIO', target_ratio=0.05, target_count=0,
                 use_max_error=False, max_error=0.001, keep_boundary=True, close_holes=0,
                 use_colors=True, color_weight=1.0, seed=0, lock_group="")
    from addon.blender.ops_simplify import _SimplifyProps
    assert set(props) == set(_SimplifyProps.__annotations__), "the stand-in lacks a property"
    props.update(options)
    op = types.SimpleNamespace(**props, _timer=None)
    op.report = lambda kind, text: reports.append((kind, text))
    return op


@pytest.fixture
def cold_kernels(monkeypatch):
    """The kernels count as not compiled, and the warm-up thread waits for ``gate`` before it
    runs (the real warm-up, or ``fail`` when set), so a test sees the warm-up still running."""
    from addon.blender import ops_simplify
    from addon.core import warmup

    real_warm_up = warmup.warm_up
    state = types.SimpleNamespace(gate=threading.Event(), fail=None, statuses=[], calls=[])

    def gated_warm_up(*args, **kwargs):
        state.calls.append((args, kwargs))
        assert state.gate.wait(60)
        if state.fail is not None:
            raise state.fail
        real_warm_up(*args, **kwargs)

    monkeypatch.setattr(warmup, "is_warm", lambda *args, **kwargs: False)
    monkeypatch.setattr(warmup, "warm_up", gated_warm_up)
    monkeypatch.setattr(warmup, "_shared", None)
    monkeypatch.setattr(ops_simplify, "TICK_SECONDS", 0.0)
    real_status = ops_simplify.set_status

    def recording_status(context, text):
        state.statuses.append(text)
        real_status(context, text)

    monkeypatch.setattr(ops_simplify, "set_status", recording_status)
    yield state
    state.gate.set()  # never leave a thread blocked behind a test
    if warmup._shared is not None:
        warmup._shared.wait(600)


def timer_ticks(op, context, n):
    from addon.blender import ops_simplify
    tick = types.SimpleNamespace(type='TIMER')
    return [ops_simplify.OBJECT_OT_scanreel_simplify.modal(op, context, tick) for _ in range(n)]


def test_modal_first_use_warms_up_in_a_thread_then_simplifies(clean_scene, cold_kernels):
    bpy = clean_scene
    from addon.blender import ops_simplify
    from addon.blender.mesh_bridge import mesh_triangles

    obj, positions, triangles, *_ = scan_mesh(bpy, k=61)
    before = snapshot(obj.data)
    reports = []
    op = modal_op(reports)
    ops_simplify._start(op, bpy.context)
    assert op._simplifier is None and op._warm_up is not None  # nothing compiled on this thread
    assert timer_ticks(op, bpy.context, 3) == [{'RUNNING_MODAL'}] * 3
    assert cold_kernels.statuses == [ops_simplify.PREPARING_TEXT] * 3
    assert op._simplifier is None and not reports
    np.testing.assert_array_equal(snapshot(obj.data)[2], before[2])

    cold_kernels.gate.set()
    assert op._warm_up.wait(600)
    # only the method in use, and the heap path only: this mesh is far below the pass switch
    assert cold_kernels.calls == [((("quadric",), False), {})]
    results = timer_ticks(op, bpy.context, 1)
    while results[-1] == {'RUNNING_MODAL'} and len(results) < 10_000:
        results += timer_ticks(op, bpy.context, 1)
    assert results[-1] == {'FINISHED'} and len(results) > 1
    assert any(text.startswith("Simplifying scan") for text in cold_kernels.statuses)
    assert abs(len(mesh_triangles(obj.data)[0]) - round(0.05 * len(triangles))) <= 1
    assert not obj.data.validate()
    assert reports[-1][0] == {'INFO'}


def test_modal_esc_during_the_warm_up_keeps_mesh(clean_scene, cold_kernels):
    bpy = clean_scene
    from addon.blender import ops_simplify

    obj, *_ = scan_mesh(bpy, k=31)
    before = snapshot(obj.data)
    n_meshes = len(bpy.data.meshes)
    reports = []
    op = modal_op(reports)
    ops_simplify._start(op, bpy.context)
    assert timer_ticks(op, bpy.context, 2) == [{'RUNNING_MODAL'}] * 2
    esc = types.SimpleNamespace(type='ESC')
    assert ops_simplify.OBJECT_OT_scanreel_simplify.modal(op, bpy.context, esc) == {'CANCELLED'}
    assert reports[-1][0] == {'WARNING'} and "mesh unchanged" in reports[-1][1]
    assert not op._warm_up.done  # cancelled while it ran; it may finish in the background
    after = snapshot(obj.data)
    assert after[0] == before[0] and len(bpy.data.meshes) == n_meshes
    np.testing.assert_array_equal(after[1], before[1])
    np.testing.assert_array_equal(after[2], before[2])


def test_modal_warm_up_failure_is_an_error(clean_scene, cold_kernels):
    bpy = clean_scene
    from addon.blender import ops_simplify

    obj, *_ = scan_mesh(bpy, k=21)
    before = snapshot(obj.data)
    cold_kernels.fail = RuntimeError("LLVM ran out of memory")
    reports = []
    op = modal_op(reports)
    ops_simplify._start(op, bpy.context)
    cold_kernels.gate.set()
    assert op._warm_up.wait(60)
    assert timer_ticks(op, bpy.context, 1) == [{'CANCELLED'}]
    assert reports[-1][0] == {'ERROR'}
    assert "could not be prepared" in reports[-1][1] and "out of memory" in reports[-1][1]
    np.testing.assert_array_equal(snapshot(obj.data)[2], before[2])


def test_modal_first_use_on_a_point_cloud_fails_at_once(clean_scene, cold_kernels):
    bpy = clean_scene
    from addon.blender import ops_simplify
    from addon.blender.mesh_bridge import new_mesh, new_object
    from addon.core import warmup

    obj = new_object("pts", new_mesh("pts", np.random.default_rng(0).random((50, 3))))
    bpy.context.view_layer.objects.active = obj
    with pytest.raises(ValueError, match="no faces"):
        ops_simplify._start(modal_op([]), bpy.context)
    assert warmup._shared is None  # no minute of compiling before this error
