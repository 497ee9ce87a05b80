"""Film scenes: materials, lights, world, camera keys, render settings and the frame loop.

Shared by the Film panel (:mod:`..ops_film`) and the headless entry point ``render/movie.py``.
Everything here works on a plain :class:`FilmOptions` and the current scene; nothing reads UI
state. One module per concern, each name re-exported here (``film.run_film``, ...):

* :mod:`.options` -- :class:`FilmOptions`, its checks and the quality presets.
* :mod:`.look` -- **materials** (Principled BSDF) read the scan's ``Col`` attribute as base
  colour and its ``intensity`` as roughness (a strong laser return means a smooth, bright
  surface); a scan with intensity but no colour gets a grey ramp of it as base colour.
  **Points** render as real Cycles point clouds through a Geometry Nodes "Mesh to Points"
  modifier (no apply step, works on 4.2 and 5.x). **Meshes** are smooth-shaded. **Light**: an
  HDR/EXR environment map when given, else a procedural Hosek-Wilkie sky plus a matching sun,
  plus rectangle area lights under the top of the scene (laser scans are often interiors that
  the sky cannot reach). AgX view transform and exposure.
* :mod:`.render_settings` -- every render setting, set explicitly.
* :mod:`.scene` -- finding and measuring the scan objects (the point radius comes from the
  measured point spacing) and :func:`build_film_scene`, all or nothing; camera keys from
  :mod:`addon.core.camera_path` samples, written in bulk (:mod:`..camera_bridge`).
* :mod:`.frames` -- :func:`render_frames`: each frame renders to a hidden temporary name and
  is renamed into place; frames are claimed with OS file locks so processes can share a film
  and a rerun redoes exactly the missing frames.
* :mod:`.outputs` -- EXR ``worldToCamera`` / ``worldToNDC`` header matrices (OpenEXR
  conventions, see :func:`exr_camera_matrices`), the contact sheet PNG (Blender's image API),
  the MP4 (Blender's FFMPEG, from the finished PNG frames).
* :mod:`.inputs` -- a ``.blend``, scans (meshed through :mod:`addon.core.reconstruct`),
  meshes, or the demo site.
* :mod:`.run` -- one shot per camera path, and :func:`run_film`, the whole film.
"""

from .options import (CAMERA_PATHS_DIR, DENOISE_QUALITY, DEVICES, GPU_BACKENDS, ENGINES, EXR_MAGIC, FORMATS, FRAME_EXT, MODES, PNG_MAGIC,
                      QUALITY, REPO_ROOT, FilmError, FilmOptions)
from .look import (_has_attribute, _new_tree, _sun_direction, add_lights, scan_material,
                   setup_color_management, setup_mesh, setup_points, setup_world)
from .render_settings import (_fps_pair, available_backends, choose_backend, configure_render,
                              cycles_preferences, device_description, engine_id, restore_render_settings,
                              save_render_settings, select_cycles_device)
from .scene import (FilmScene, apply_path, build_film_scene, ensure_camera,
                    film_objects, is_point_object, point_radius, resolve_for_scene, scene_bounds,
                    scene_offset, scene_site, scene_site_frame)
from .frames import (FilmReport, FrameClaim, FrameWriteError, _fmt_time, _lock, _remove_partials,
                     frame_digest, frame_path, is_complete, read_sidecar, render_frames,
                     scene_signature, sidecar_path)
from .outputs import (contact_sheet, encode_mp4, extension_folder, extension_package, exr_camera_matrices,
                      load_frame_pixels, output_folder, save_png, user_folder, write_exr_header, write_json)
from .inputs import (MESH_IMPORTERS, _import_with_blender, _scan_objects,
                     build_demo_scene, camera_path_files, load_inputs, mesh_scans)
from .run import (FilmResult, _encode_whole_film, film_metadata, finish_shot, frame_settings, is_generated, prepare_paths,
                  render_shot, run_film, shot_frames)

__all__ = [name for name in dir() if not name.startswith("__")]
