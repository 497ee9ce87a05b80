"""Film options: the plain :class:`FilmOptions` every film render reads, its checks, the quality
presets and the names (engines, formats, modes) the Film panel and ``render/movie.py`` offer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...core.spacing import POINT_RADIUS_PER_SPACING

REPO_ROOT = Path(__file__).resolve().parents[3]
CAMERA_PATHS_DIR = REPO_ROOT / "camera_paths"
ENGINES = ("CYCLES", "EEVEE", "WORKBENCH")
FORMATS = ("png", "exr", "mp4")
MODES = ("points", "mesh", "both")
STATIONS = "scanreel_stations"                # on a film mesh: {station name: origin}
SHOW_POINTS = "scanreel_film_points"          # on a point object: shown in every mode (its
                                              # scan could not be surfaced, reconstruct.surfaced)
GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI")       # Cycles' order of preference
DEVICES = ("AUTO", "CPU", "GPU") + GPU_BACKENDS
FRAME_EXT = {"png": ".png", "exr": ".exr", "mp4": ".png"}
QUALITY = {
    # resolution, samples, denoise, max light bounces, frame step. Every preset renders every
    # frame (a film at the path's own fps) and denoises (OpenImageDenoise): at these sample counts
    # the denoiser, not more samples, is what makes a frame clean. Measured on the demo frame with
    # tests/bench/bench_film_quality.py (PSNR against the same pixels, a crop of the full-size
    # frame, at 512 spp, 8 bounces, denoised HIGH; CPU seconds, 2 threads, shared machine):
    # * preview: 1 sample, 1 bounce, OIDN FAST: what fits the demo film's 216 frames in 10
    #   minutes on 2 cores (`render/movie.py --format mp4`, make film's command). A frame by part
    #   (tests/bench/bench_film.py --parts, CPU s of the process on 2 threads; persistent data,
    #   so after the first frame nothing re-syncs: 0.001 s): path tracing 2.35, the denoiser
    #   about 1.7 at BALANCED and 1.1 at FAST, Blender's write-back and PNG save 0.11, our frame
    #   loop (claims, checks, sidecars, renames) 0.02. Side by side on one warm scene: with the
    #   160x90 middle crop at 512 spp, FAST 4.0 CPU s at 40.9 dB, BALANCED 4.9 (1.24x) at 41.7
    #   dB; with an 80x44 crop (--once) FAST 3.77 at 42.2 dB, BALANCED 42.0 dB, 2 spp 7.58 at
    #   43.7 dB, 2 bounces 4.48 at 42.0 dB, no area lights 4.38 but a dark frame (15.5 dB), no
    #   denoiser 2.68 at 17.4 dB. Still camera: identical frames (no flicker). Path tracing is
    #   the rest and 1 spp, 1 bounce its floor (the light tree and the world's importance
    #   sampling made no measurable difference). The same movie.py command (the meshed demo
    #   as a .blend, --quality preview --frames 1-6: 18 frames) with FAST and with BALANCED,
    #   alternating, twice each: 68.1 against 83.7 CPU s in all (0.81x; startup included).
    # * film: 10 samples, 2 bounces (was 16 and 4: 127 CPU s, 63 s a frame on 2 quiet cores,
    #   49.7 dB against a 512-spp crop rendered with adaptive sampling). 12 spp / 2 bounces took
    #   0.75x the CPU time at 49.1 dB, 8 / 2 0.55x at 48.8 dB: noise hardly changes with samples
    #   once denoised, while the time goal (60 s a frame on 2 cores) needs the cut. Checked
    #   side by side (bench --once, 160x90 crop at 512 spp without adaptive sampling): 10 / 2
    #   took 42.8 s (83.3 CPU s, BVH build included) at 49.2 dB; 16 / 4 69.8 s at 50.1 dB;
    #   a still camera's frames are identical (no flicker).
    "preview": ((640, 360), 1, True, 1, 1),
    "film": ((1280, 720), 10, True, 2, 1),
    "final": ((1920, 1080), 64, True, 8, 1),
}
# OpenImageDenoise quality per preset: at 640x360 on 2 cores HIGH (with the ACCURATE prefilter)
# took 20-38 s a frame against 3-4 s for FAST/BALANCED (bunny, shared machine). At 1 spp on the
# demo FAST saves 0.6-0.9 of BALANCED's 1.7 CPU s a frame for at most 0.8 dB (40.9 against 41.7
# dB on the 160x90 crop, 42.2 against 42.0 on the 80x44 one; see preview above: both far above
# the 32 dB goal), so the preview, whose 216 frames are the demo film's time, denoises FAST; the
# film preset keeps BALANCED (its 10 spp frames cost 40 s, the denoiser little of it).
DENOISE_QUALITY = {"preview": "FAST", "film": "BALANCED", "final": "HIGH"}
DENOISE_QUALITIES = ("HIGH", "BALANCED", "FAST")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EXR_MAGIC = b"\x76\x2f\x31\x01"


#: movie.py --register choices -> the Register Stations operator's methods
REGISTER_METHODS = {"markers": "MARKERS", "icp": "ICP", "both": "MARKERS_ICP"}


class FilmError(ValueError):
    """A film could not be set up or rendered (bad input, missing file, failed frame)."""


@dataclass
class FilmOptions:
    """Everything a film render needs, as plain values (the Film panel and movie.py fill it)."""

    engine: str = "CYCLES"
    device: str = "AUTO"                       # Cycles: AUTO, CPU, GPU or a backend (DEVICES)
    samples: int = 64
    resolution: tuple[int, int] = (1280, 720)
    denoise: bool = False
    denoise_quality: str = "BALANCED"          # OpenImageDenoise: HIGH, BALANCED or FAST
    output: Path = Path("out/film")
    format: str = "png"
    mode: str = "both"
    frames: tuple[int, int] | None = None      # inclusive; None: the path's range
    exposure: float = 0.0
    environment: Path | None = None            # HDR/EXR; None: procedural sky
    environment_strength: float = 1.0
    sun_strength: float = 3.0
    sun_elevation: float = 35.0                # degrees
    sun_azimuth: float = 140.0                 # degrees, from +X towards +Y
    area_lights: bool = True
    area_power: float = 40.0                   # W per m^2 of light
    threads: int = 0                           # render threads; 0: every core
    point_radius: float | None = None          # m; None: from the point spacing
    point_radius_scale: float = POINT_RADIUS_PER_SPACING   # radius = scale * median spacing
    seed: int = 0
    max_bounces: int = 6                       # Cycles; interiors bounce a lot, so keep it low
    frame_step: int = 1                        # render every n-th frame (previews)
    contact_sheet: bool = True
    transparent: bool = False                  # PNG/EXR with alpha where nothing was hit (compositing)
    skip_existing: bool = True
    register: str | None = None                # "markers", "icp", "both": register scan stations
    marker_radius: float = 0.2                 # m, sphere targets for register
    register_report: bool = False              # write <scan>.registration.json beside each scan
    up_axis: str = "auto"                      # the inputs' up axis (addon.core.up_axis), turned to Z

    def validate(self) -> None:
        if self.engine not in ENGINES:
            raise FilmError(f"engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.denoise_quality not in DENOISE_QUALITIES:
            raise FilmError(f"denoise quality must be one of {', '.join(DENOISE_QUALITIES)}, "
                            f"got {self.denoise_quality!r}")
        if str(self.device).upper() not in DEVICES:
            raise FilmError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.format not in FORMATS:
            raise FilmError(f"format must be one of {', '.join(FORMATS)}, got {self.format!r}")
        if self.mode not in MODES:
            raise FilmError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        from ...core.up_axis import UP_AXES
        if str(self.up_axis).upper() not in (*UP_AXES, "AUTO"):
            raise FilmError(f"up axis must be auto or one of {', '.join(UP_AXES)}, got {self.up_axis!r}")
        if self.register not in (None, *REGISTER_METHODS):
            raise FilmError(f"register must be one of {', '.join(REGISTER_METHODS)}, got {self.register!r}")
        w, h = self.resolution
        if not (4 <= w <= 16384 and 4 <= h <= 16384):
            raise FilmError(f"resolution {w}x{h} out of range (4..16384)")
        if not 1 <= self.samples <= 65536:
            raise FilmError(f"samples must be 1..65536, got {self.samples}")
        if self.frames is not None and self.frames[1] < self.frames[0]:
            raise FilmError(f"empty frame range {self.frames[0]}-{self.frames[1]}")
        if self.frame_step < 1 or self.max_bounces < 0:
            raise FilmError("frame step must be >= 1 and bounces >= 0")
        for name, low, what in _NUMBERS:
            value = getattr(self, name)
            if value is None and name == "point_radius":
                continue
            if not _finite_at_least(value, low, strict=(what == ">")):
                flag = "--" + name.replace("_", "-")
                raise FilmError(f"{flag} must be a finite number{'' if low is None else f' {what} {low:g}'}, "
                                f"got {value!r}")
        if self.environment is not None and not Path(self.environment).is_file():
            raise FilmError(f"{self.environment}: environment map not found")


#: (option, lower bound or None, ">" strict or ">=") for the numeric options: a NaN exposure or an
#: infinite light renders black or white frames for hours, a negative radius hides the points.
_NUMBERS = (("exposure", None, ""), ("environment_strength", 0.0, ">="),
            ("sun_strength", 0.0, ">="), ("sun_elevation", None, ""), ("sun_azimuth", None, ""),
            ("area_power", 0.0, ">="), ("point_radius", 0.0, ">"), ("point_radius_scale", 0.0, ">"))


def _finite_at_least(value, low, strict) -> bool:
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return False
    return low is None or (value > low if strict else value >= low)


def check_target_ratio(ratio) -> float:
    """The share of faces a film's scan meshes keep (``--simplify-ratio``): 0 < ratio <= 1."""
    if not _finite_at_least(ratio, 0.0, strict=True) or ratio > 1.0:
        raise FilmError(f"--simplify-ratio must be a number in (0, 1], got {ratio!r}")
    return float(ratio)
