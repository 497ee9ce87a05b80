"""What the ScanReel operators share: the active-mesh poll, result reports, and the start and end
of a modal run.

A modal run (Simplify, Render Film from the UI) is a window-manager timer that calls the
operator's ``modal`` every ``interval`` seconds, a progress bar and a status-bar line; whatever
way it ends (done, error, Esc) :func:`end_modal` takes all three down again.
"""


def poll_active_mesh(cls, context, missing_hint: str = "") -> bool:
    """Shared ``poll`` of the operators that work on the active mesh object in Object Mode.

    Sets the poll message Blender shows on the greyed-out button (``cls.poll_message_set``).
    """
    obj = context.active_object
    if obj is None or obj.type != 'MESH':
        cls.poll_message_set("No active mesh object" + (f" ({missing_hint})" if missing_hint else ""))
        return False
    if context.mode != 'OBJECT':
        cls.poll_message_set("Switch to Object Mode first")
        return False
    return True


def cancelled(op, error) -> set:
    """Report ``error`` (an exception or a message) as the operator's error and cancel.

    Messages are reported as given: callers translate their own templates with
    ``bpy.app.translations.pgettext_rpt`` before filling in values (see ops_import); errors from
    the readers (addon.formats, no bpy) stay in English.
    """
    op.report({'ERROR'}, str(error))
    return {'CANCELLED'}


def finished(op, message: str) -> set:
    """Report ``message`` as the operator's result and finish."""
    op.report({'INFO'}, message)
    return {'FINISHED'}


def set_status(context, text) -> None:
    """Show ``text`` in the status bar (None gives it back to Blender); silent without a workspace."""
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(text)


def begin_modal(op, context, interval: float, total: float = 1.0) -> set:
    """Start ``op``'s modal run: a progress bar from 0 to ``total`` and a timer every ``interval``
    seconds (kept in ``op._timer``). Returns ``{'RUNNING_MODAL'}`` for ``invoke``."""
    wm = context.window_manager
    wm.progress_begin(0.0, total)
    op._timer = wm.event_timer_add(interval, window=context.window)
    wm.modal_handler_add(op)
    return {'RUNNING_MODAL'}


def end_modal(op, context) -> None:
    """End ``op``'s modal run: remove its timer (once), the progress bar and the status text."""
    wm = context.window_manager
    if getattr(op, "_timer", None) is not None:
        wm.event_timer_remove(op._timer)
        op._timer = None
    wm.progress_end()
    set_status(context, None)

