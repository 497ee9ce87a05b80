"""Camera samples <-> Blender camera animation, in bulk, on 4.2 (legacy actions) and 5.x (layered).

:func:`key_camera` writes one key per film frame for location, rotation (quaternion), lens and
depth of field with ``keyframe_points.add`` + one ``foreach_set`` per curve; it never calls
``keyframe_insert`` in a loop. Keys are LINEAR: the path maths already gave every frame, and
Bezier handles between baked frames would overshoot on sharp turns.

:func:`read_camera` samples any animated camera back into arrays (it evaluates the scene per
frame, so constraints, drivers and hand-made keys all count), for export to JSON.

Coordinates: Blender world = common frame - ``offset`` (the scan objects' ``scanreel_offset``).
"""

from __future__ import annotations

import numpy as np

import bpy

from ..core.camera_path import CameraSamples
from ..core.rotation import make_continuous, matrix_to_quaternions


def ensure_fcurve(id_data, data_path: str, index: int = 0, group: str | None = None):
    """The F-curve for ``data_path[index]`` of ``id_data``, created (with its action) if needed."""
    ad = id_data.animation_data or id_data.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{id_data.name}Action")
    act = ad.action
    if hasattr(act, "fcurve_ensure_for_datablock"):            # 4.4+: layered actions
        return act.fcurve_ensure_for_datablock(id_data, data_path, index=index,
                                               group_name=group or "")
    fc = act.fcurves.find(data_path, index=index)               # 4.2: legacy action
    return fc or act.fcurves.new(data_path, index=index, action_group=group or "")


def iter_fcurves(id_data) -> list:
    """All F-curves animating ``id_data`` (4.2 legacy or 5.x channelbag)."""
    ad = id_data.animation_data
    act = ad and ad.action
    if not act:
        return []
    if hasattr(act, "fcurves") and not getattr(act, "is_action_layered", False):
        return list(act.fcurves)
    from bpy_extras import anim_utils
    cb = anim_utils.action_get_channelbag_for_slot(act, ad.action_slot)
    return list(cb.fcurves) if cb else []


_LINEAR = None


def _linear_value() -> int:
    global _LINEAR
    if _LINEAR is None:
        _LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    return _LINEAR


def set_keys(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Replace the keys of ``fcurve`` with (frames, values), LINEAR, in one ``foreach_set``."""
    frames = np.asarray(frames, np.float32).ravel()
    values = np.asarray(values, np.float32).ravel()
    points = fcurve.keyframe_points
    if len(points):
        points.clear()
    points.add(len(frames))
    co = np.column_stack([frames, values]).ravel()
    points.foreach_set("co", co)
    # Handles sit on the key itself: irrelevant for LINEAR, but tidy in the graph editor.
    points.foreach_set("handle_left", co)
    points.foreach_set("handle_right", co)
    points.foreach_set("interpolation", np.full(len(frames), _linear_value(), np.int32))
    fcurve.update()


def key_camera(cam_obj, samples: CameraSamples, offset=(0.0, 0.0, 0.0)) -> None:
    """Key a camera object (and its camera data) with per-frame samples.

    Parameters
    ----------
    cam_obj : bpy.types.Object of type CAMERA
    samples : CameraSamples
        Common-frame locations; ``offset`` is subtracted so they match the scan objects.
    offset : (3,) float
        The scene's ``scanreel_offset``.

    Existing location / rotation / lens / focus keys are replaced; others are kept.
    """
    frames = samples.frames
    loc = samples.locations - np.asarray(offset, np.float64)
    cam_obj.rotation_mode = 'QUATERNION'
    for i in range(3):
        set_keys(ensure_fcurve(cam_obj, "location", i, "Object Transforms"), frames, loc[:, i])
    q = make_continuous(samples.rotations)
    for i in range(4):
        set_keys(ensure_fcurve(cam_obj, "rotation_quaternion", i, "Object Transforms"), frames, q[:, i])
    cam = cam_obj.data
    set_keys(ensure_fcurve(cam, "lens", 0), frames, samples.lens)
    cam.dof.use_dof = samples.use_dof
    if samples.use_dof:
        focus = np.where(np.isfinite(samples.focus_distance), samples.focus_distance, 10.0)
        set_keys(ensure_fcurve(cam, "dof.focus_distance", 0), frames, np.maximum(focus, 0.01))
        set_keys(ensure_fcurve(cam, "dof.aperture_fstop", 0), frames, samples.fstop)
    # Key the first frame's values in directly, so an un-evaluated scene already shows them.
    cam_obj.location = loc[0]
    cam_obj.rotation_quaternion = q[0]
    cam.lens = float(samples.lens[0])


def read_camera(scene, cam_obj, frames, offset=(0.0, 0.0, 0.0)) -> CameraSamples:
    """Sample an (animated) camera at ``frames`` by evaluating the scene.

    Returns common-frame samples (``offset`` added back). The scene's current frame is restored.
    """
    frames = np.asarray(frames, np.int64)
    current = scene.frame_current
    k = len(frames)
    mats = np.empty((k, 4, 4))
    lens = np.empty(k)
    focus = np.empty(k)
    fstop = np.empty(k)
    use_dof = False
    try:
        for i, f in enumerate(frames.tolist()):
            scene.frame_set(f)
            mats[i] = np.array(cam_obj.matrix_world)
            cam = cam_obj.data
            lens[i] = cam.lens
            use_dof = use_dof or cam.dof.use_dof
            focus[i] = cam.dof.focus_distance
            fstop[i] = cam.dof.aperture_fstop
    finally:
        scene.frame_set(current)
    rot = mats[:, :3, :3] / np.linalg.norm(mats[:, :3, :3], axis=1, keepdims=True)   # drop scale
    return CameraSamples(frames=frames, locations=mats[:, :3, 3] + np.asarray(offset, np.float64),
                         rotations=make_continuous(matrix_to_quaternions(rot)), lens=lens,
                         focus_distance=focus if use_dof else np.full(k, np.nan),
                         fstop=fstop if use_dof else np.full(k, np.nan), fps=scene.render.fps / scene.render.fps_base)
