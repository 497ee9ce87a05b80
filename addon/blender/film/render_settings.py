"""Render settings: every setting a film depends on, set explicitly from :class:`FilmOptions`
(so a ``.blend``'s own settings never leak in)."""

from __future__ import annotations

import math

import bpy

from .options import DEVICES, GPU_BACKENDS, FilmError, FilmOptions

# --------------------------------------------------------------------------- Cycles device

def choose_backend(request: str, configured: str, available: dict) -> str | None:
    """The Cycles GPU backend to render with, or None for the CPU.

    Parameters
    ----------
    request : one of :data:`DEVICES`
        ``AUTO``: the backend set in Blender's preferences (System > Cycles Render Devices) when
        it has a device, else the first of OptiX, CUDA, HIP, Metal, oneAPI that has one, else
        the CPU. ``GPU``: the same, but an error without a GPU. ``CPU``. Or a backend by name.
    configured : str
        The preferences' ``compute_device_type`` (``NONE`` when the user set none).
    available : dict backend -> int
        Number of (non-CPU) devices Cycles finds for each backend.
    """
    request = request.upper()
    if request not in DEVICES:
        raise FilmError(f"device must be one of {', '.join(DEVICES)}, got {request!r}")
    if request == "CPU":
        return None
    if request in GPU_BACKENDS:
        if not available.get(request):
            found = [b for b in GPU_BACKENDS if available.get(b)]
            raise FilmError(f"no {request} device found" + (f" (found: {', '.join(found)})" if found
                                                             else "; this machine has no Cycles GPU"))
        return request
    if configured in GPU_BACKENDS and available.get(configured):
        return configured
    for backend in GPU_BACKENDS:
        if available.get(backend):
            return backend
    if request == "GPU":
        raise FilmError("no Cycles GPU device found (OptiX, CUDA, HIP, Metal or oneAPI); use --device cpu")
    return None


def cycles_preferences():
    """The Cycles add-on preferences (compute device type and devices), or None."""
    addon = bpy.context.preferences.addons.get("cycles")
    return None if addon is None else addon.preferences


def available_backends(prefs) -> dict:
    """backend -> number of its non-CPU devices (asks Cycles to look for devices first)."""
    if prefs is None:
        return {}
    try:
        prefs.refresh_devices()
    except (AttributeError, RuntimeError):
        pass
    counts = {}
    for backend in GPU_BACKENDS:
        try:
            devices = prefs.get_devices_for_type(backend)
        except (TypeError, ValueError, RuntimeError):
            devices = []
        counts[backend] = sum(1 for d in devices if d.type != 'CPU')
    return counts


def select_cycles_device(scene, request: str = "AUTO") -> str | None:
    """Point Cycles at the device :func:`choose_backend` picks; returns the backend or None (CPU).

    For a GPU backend the preferences' device type is set to it and, when the user enabled
    none of its devices, all of them are enabled (what Blender's own GPU render needs).
    """
    prefs = cycles_preferences()
    configured = getattr(prefs, "compute_device_type", "NONE") if prefs is not None else "NONE"
    backend = choose_backend(request, configured, available_backends(prefs) if request.upper() != "CPU" else {})
    if backend is None:
        scene.cycles.device = 'CPU'
        return None
    if prefs.compute_device_type != backend:
        prefs.compute_device_type = backend
    devices = [d for d in prefs.get_devices_for_type(backend) if d.type != 'CPU']
    if not any(d.use for d in devices):
        for d in devices:
            d.use = True
    scene.cycles.device = 'GPU'
    return backend


def device_description(scene) -> str:
    """What Cycles renders on, for logs: ``CPU`` or ``OPTIX (NVIDIA H100 ...)``."""
    if scene.render.engine != 'CYCLES' or scene.cycles.device != 'GPU':
        return "CPU"
    prefs = cycles_preferences()
    backend = prefs.compute_device_type
    names = [d.name for d in prefs.get_devices_for_type(backend) if d.use and d.type != 'CPU']
    return f"{backend} ({', '.join(names)})"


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
    r.film_transparent = options.transparent
    r.use_motion_blur = False
    r.use_border = r.use_crop_to_border = False     # a .blend's render region would crop every frame
    if hasattr(r, "use_persistent_data"):
        r.use_persistent_data = True        # keep the BVH between frames: only the camera moves
    r.threads_mode = 'FIXED' if options.threads > 0 else 'AUTO'
    if options.threads > 0:
        r.threads = options.threads
    if options.engine == "CYCLES":
        c = scene.cycles
        backend = select_cycles_device(scene, options.device)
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
            if hasattr(c, "denoising_quality"):        # 4.1+
                c.denoising_quality = options.denoise_quality
            # the albedo/normal prefilter costs as much as the denoise itself at low quality
            c.denoising_prefilter = 'ACCURATE' if options.denoise_quality == "HIGH" else 'FAST'
            if hasattr(c, "denoising_use_gpu"):
                c.denoising_use_gpu = backend is not None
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
        im.color_mode = 'RGBA' if options.transparent else 'RGB'
        im.color_depth = '8'
        im.compression = 15


def _fps_pair(fps: float) -> tuple[int, float]:
    """Blender's (fps, fps_base) for a frame rate (29.97 -> (30, 1.001))."""
    whole = round(fps)
    if abs(fps - whole) < 1e-6:
        return int(whole), 1.0
    return int(math.ceil(fps)), math.ceil(fps) / fps


# --------------------------------------------------------------------------- restoring

_SAVED = {
    "render": ("engine", "resolution_x", "resolution_y", "resolution_percentage", "pixel_aspect_x",
               "pixel_aspect_y", "fps", "fps_base", "use_stamp", "use_file_extension", "use_overwrite",
               "use_placeholder", "film_transparent", "use_motion_blur", "use_border", "use_crop_to_border",
               "use_persistent_data", "filepath"),
    "render.image_settings": ("media_type", "file_format", "color_mode", "color_depth", "compression",
                              "exr_codec"),
    "cycles": ("device", "samples", "use_adaptive_sampling", "seed", "use_animated_seed", "max_bounces",
               "diffuse_bounces", "glossy_bounces", "transmission_bounces", "transparent_max_bounces",
               "caustics_reflective", "caustics_refractive", "use_denoising", "denoiser",
               "denoising_quality", "denoising_prefilter",
               "denoising_use_gpu"),
    "eevee": ("taa_render_samples",),
    "display": ("render_aa",),
    "display.shading": ("light", "color_type"),
    "view_layers[0]": ("use_pass_z", "use_pass_normal"),
}


def _owner(scene, dotted):
    obj = scene
    for part in dotted.split("."):
        if part.endswith("[0]"):
            obj = getattr(obj, part[:-3])[0]
        else:
            obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def save_render_settings(scene) -> list:
    """The render settings :func:`configure_render` changes, as [(owner path, name, value)]."""
    saved = []
    for dotted, names in _SAVED.items():
        owner = _owner(scene, dotted)
        for name in names if owner is not None else ():
            if hasattr(owner, name):
                saved.append((dotted, name, getattr(owner, name)))
    return saved


def restore_render_settings(scene, saved) -> None:
    """Put back what :func:`save_render_settings` saved (file format first: it decides which
    colour depths and codecs exist)."""
    for dotted, name, value in saved:
        owner = _owner(scene, dotted)
        try:
            setattr(owner, name, value)
        except (TypeError, AttributeError, ValueError):
            pass                              # an option the other format does not have
