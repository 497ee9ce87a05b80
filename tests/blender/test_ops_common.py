"""addon.blender.ops_common: the helpers every ScanReel operator shares."""

import types


def test_reports_cancel_and_finish(blender):
    from addon.blender.ops_common import cancelled, finished

    reports = []
    op = types.SimpleNamespace(report=lambda kind, text: reports.append((kind, text)))
    assert cancelled(op, ValueError("scan.ptx, line 3: bad")) == {'CANCELLED'}
    assert finished(op, "done") == {'FINISHED'}
    assert reports == [({'ERROR'}, "scan.ptx, line 3: bad"), ({'INFO'}, "done")]


def test_end_modal_removes_the_timer_once(blender):
    from addon.blender.ops_common import end_modal

    context = blender.context
    wm = context.window_manager
    wm.progress_begin(0.0, 1.0)
    op = types.SimpleNamespace(_timer=wm.event_timer_add(10.0))
    end_modal(op, context)
    assert op._timer is None
    end_modal(op, context)  # a second end (Esc after an error) is harmless
    end_modal(types.SimpleNamespace(), context)  # nor does it need a timer at all
