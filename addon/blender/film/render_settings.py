"""Render settings: every setting a film depends on, set explicitly from :class:`FilmOptions`
(so a ``.blend``'s own settings never leak in)."""

from __future__ import annotations

import math

import bpy

from .options import FilmOptions

# --------------------------------------------------------------------------- render settings

def engine_id(engine: str) -> str:
    """Blender's engine identifier for CYCLES / EEVEE / WORKBENCH on this version."""
    if engine == "CYCLES":
        return "CYCLES"
    if engine == "WORKBENCH":
        return "BLENDER_WORKBENCH"
    # 4.2-4.x call the new EEVEE BLENDER_EEVEE_NEXT; 5.0 renamed it back to BLENDER_EEVEE.
    return "BLENDER_EEVEE_NEXT" if bpy.app.version < (4, 5, 0) else "BLENDER_EEVEE"


def configure_render(scene, options: FilmOptions, fps: float = 24.0) -> None:
    """Set every render setting explicitly (a .blend's own settings never leak in)."""
    r = scene.render
    r.engine = engine_id(options.engine)
    r.resolution_x, r.resolution_y = options.resolution
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.fps, r.fps_base = _fps_pair(fps)
    r.use_stamp = False
    r.use_file_extension = False            # we always give the exact (temporary) file name
    r.use_overwrite = True
    r.use_placeholder = False
    r.film_transparent = False
    r.use_motion_blur = False
    if hasattr(r, "use_persistent_data"):
        r.use_persistent_data = True        # keep the BVH between frames: only the camera moves
    if options.engine == "CYCLES":
        c = scene.cycles
        c.device = 'CPU'
        c.samples = options.samples
        # Adaptive sampling's filter passes cost more than they save at low sample counts.
        c.use_adaptive_sampling = options.samples >= 64
        c.seed = options.seed
        c.use_animated_seed = False
        c.max_bounces = options.max_bounces
        c.diffuse_bounces = min(3, options.max_bounces)
        c.glossy_bounces = min(2, options.max_bounces)
        c.transmission_bounces = 2
        c.transparent_max_bounces = 4
        c.caustics_reflective = c.caustics_refractive = False
        c.use_denoising = options.denoise
        if options.denoise:
            c.denoiser = 'OPENIMAGEDENOISE'
            if hasattr(c, "denoising_use_gpu"):
                c.denoising_use_gpu = False
    elif options.engine == "EEVEE":
        scene.eevee.taa_render_samples = options.samples
    else:
        shading = scene.display.shading
        shading.light = 'STUDIO'
        shading.color_type = 'VERTEX'
        scene.display.render_aa = '8'
    vl = scene.view_layers[0]
    exr = options.format == "exr"
    vl.use_pass_z = exr
    vl.use_pass_normal = exr
    im = r.image_settings
    if exr:
        if hasattr(im, "media_type"):
            im.media_type = 'MULTI_LAYER_IMAGE'
        im.file_format = 'OPEN_EXR_MULTILAYER'
        im.color_depth = '32'               # depth in metres needs full floats
        im.exr_codec = 'ZIP'
    else:
        if hasattr(im, "media_type"):
            im.media_type = 'IMAGE'
        im.file_format = 'PNG'
        im.color_mode = 'RGB'
        im.color_depth = '8'
        im.compression = 15


def _fps_pair(fps: float) -> tuple[int, float]:
    """Blender's (fps, fps_base) for a frame rate (29.97 -> (30, 1.001))."""
    whole = round(fps)
    if abs(fps - whole) < 1e-6:
        return int(whole), 1.0
    return int(math.ceil(fps)), math.ceil(fps) / fps
