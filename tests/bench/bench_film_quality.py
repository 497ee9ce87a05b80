"""Film preset quality and cost: time per frame, PSNR against a many-sample reference, flicker.

Goals (issue 13): the ``film`` preset (1280x720) renders a demo frame in at most 60 s on 2 cores
with a PSNR of at least 32 dB against the same frame rendered with at least 512 samples; frames
of a still camera do not flicker (the sampling seed is fixed, so the same view renders the same
noise). Also prints what each setting costs: the preset's frame time with the denoiser off, with
half and double samples and bounces, without the area lights, ... and each variation's PSNR
against the reference, so a cheaper preset can be chosen by its noise.

The reference is a border (crop) render of a region of the full-resolution frame
(``--reference-crop``, default the middle quarter of the width and of the height: 320x180
pixels of a 1280x720 frame), so the film frame's own pixels are compared, at full resolution, with the same pixels
rendered at 512 samples (denoised HIGH, 8 bounces). ``--reference-scale`` instead renders the
whole frame at a reduced resolution and box-filters the film frame down to it (a weaker test:
filtering hides noise). ``--reference-cache`` keeps the reference between runs.

Run as a plain script, under the heavy lock on a shared machine (not collected by pytest)::

    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_film_quality.py \\
        --scene /tmp/demo_film.blend --build-only      # once: mesh the demo, save it
    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_film_quality.py \\
        --scene /tmp/demo_film.blend [--quality film] [--reference-samples 512] \\
        [--reference-crop 0.375,0.375,0.625,0.625] [--reference-cache /tmp/ref.npy] \\
        [--threads 2] [--costs] [--try samples=10,max_bounces=2 ...]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def psnr(a, b) -> float:
    mse = float(((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2).mean())
    return float("inf") if mse == 0 else 10 * np.log10(1.0 / mse)


def box_down(px, factor: int):
    h, w, c = px.shape
    h, w = h // factor * factor, w // factor * factor
    return px[:h, :w].reshape(h // factor, factor, w // factor, factor, c).mean((1, 3))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quality", default="film", choices=("preview", "film", "final"))
    ap.add_argument("--reference-samples", type=int, default=512)
    ap.add_argument("--reference-scale", type=float, default=None,
                    help="instead of a crop: the whole frame at this fraction of the preset's size "
                         "(the film frame box-filtered down to it)")
    ap.add_argument("--reference-crop", default="0.375,0.375,0.625,0.625", metavar="X0,Y0,X1,Y1",
                    help="the reference's region of the full-size frame, fractions from the top left")
    ap.add_argument("--reference-cache", default=None, metavar="NPY",
                    help="load the reference pixels from here when they were rendered with the same "
                         "scene, frame, crop and samples; else render and save them")
    ap.add_argument("--try", dest="tries", action="append", default=[], metavar="K=V,...",
                    help="a candidate preset: FilmOptions fields (samples, max_bounces, denoise, "
                         "denoise_quality) or cycles.NAME settings, timed and compared like the "
                         "--costs variations (repeatable)")
    ap.add_argument("--threads", type=int, default=2, help="Cycles threads (a 2-core laptop: 2)")
    ap.add_argument("--frame", type=int, default=36)
    ap.add_argument("--path", default=str(ROOT / "camera_paths" / "stalls_crane.json"))
    ap.add_argument("--demo-points", type=int, default=None)
    ap.add_argument("--costs", action="store_true", help="also time each setting's variations")
    ap.add_argument("--scene", default=None,
                    help="a .blend of the meshed demo: opened when it exists, else built and saved "
                         "there (loading the demo takes minutes; each benchmark run then fits 10)")
    ap.add_argument("--build-only", action="store_true", help="with --scene: build and save, no renders")
    ap.add_argument("--costs-only", action="store_true",
                    help="only the preset's time and each setting's cost (no reference, no flicker)")
    ap.add_argument("--flicker-full", action="store_true", help="measure flicker at the preset's size")
    ap.add_argument("--flicker-scale", type=float, default=0.25, help="flicker frames' size, a fraction")
    ap.add_argument("--variations", default="",
                    help="with --costs/--costs-only: only these (comma-separated labels)")
    ap.add_argument("--once", action="store_true",
                    help="render the preset and each variation once (the preset's time then "
                         "includes the BVH build; for a loaded machine)")
    args = ap.parse_args()
    # the frames rendered go to a scratch folder removed at the end (the reference that
    # --reference-cache keeps is written to its own path, not in here)
    work = Path(tempfile.mkdtemp(prefix="bench_quality_"))
    try:
        _bench(args, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _bench(args, work: Path):
    """The benchmark proper (:func:`main`'s options ``args``), rendering into ``work``."""
    import bpy
    from addon.blender import film
    from addon.core import camera_path as cpath

    (w, h), samples, denoise, bounces, _ = film.QUALITY[args.quality]
    # the preset exactly as render/movie.py --quality sets it (its denoiser quality included)
    base = dict(resolution=(w, h), samples=samples, denoise=denoise, max_bounces=bounces, mode="mesh",
                output=work, device="CPU", denoise_quality=film.DENOISE_QUALITY[args.quality])
    t0 = time.perf_counter()
    if args.scene and Path(args.scene).is_file():
        bpy.ops.wm.open_mainfile(filepath=str(Path(args.scene).resolve()))
        print(f"demo scene opened from {args.scene} in {time.perf_counter() - t0:.1f} s")
    else:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        film.build_demo_scene(film.FilmOptions(**base), n_points=args.demo_points, progress=lambda s: None)
        print(f"demo scene loaded in {time.perf_counter() - t0:.1f} s")
        if args.scene:      # the meshed demo, so the next run spends its time rendering
            bpy.ops.wm.save_as_mainfile(filepath=str(Path(args.scene).resolve()))
            print(f"saved the demo scene to {args.scene}")
            if args.build_only:
                return
    scene = bpy.context.scene
    path = cpath.read_path(args.path)
    film.build_film_scene(scene, path, film.FilmOptions(**base))

    def render(name, frame=args.frame, tweak=None, **changes):
        """Render one frame with these option changes (and ``tweak(scene)`` after the film's
        render settings); returns (seconds of the render alone, pixels)."""
        options = film.FilmOptions(**{**base, **changes})
        film.configure_render(scene, options, path.fps)
        scene.render.threads_mode = 'FIXED'
        scene.render.threads = args.threads
        if tweak is not None:
            tweak(scene)
        if not changes.get("area_lights", True):
            for obj in bpy.data.objects:
                if obj.get("scanreel_light") and obj.data.type == 'AREA':
                    obj.hide_render = True
        cpu0 = time.process_time()
        report = film.render_frames(scene, work / name, [frame], "png", progress=lambda s: None)
        cpu[name] = time.process_time() - cpu0
        for obj in bpy.data.objects:
            if obj.get("scanreel_light"):
                obj.hide_render = False
        return report.seconds[frame], film.load_frame_pixels(film.frame_path(work / name, frame, "png"))

    # CPU seconds of each render (all threads): on a shared, overloaded machine the wall time
    # says little; CPU seconds / threads is what a quiet machine with that many cores would take
    cpu = {}

    t_film, px = render("preset")
    first = "preset"
    if not args.once:
        t_film, px = render("preset_again")     # the film's steady state: BVH kept (persistent data)
        first = "preset_again"
    print(f"{args.quality} preset {w}x{h} {samples} spp, {bounces} bounces, denoise {denoise} "
          f"{base['denoise_quality']}: {t_film:.1f} s per frame on {args.threads} thread(s), "
          f"{cpu[first]:.1f} CPU s (quiet machine about {cpu[first] / args.threads:.1f} s)"
          f"{' (goal <= 60 s)' if args.quality == 'film' else ''}", flush=True)

    def no_adaptive(sc):
        # every pixel gets all the reference's samples (configure_render turns adaptive sampling
        # on from 64 samples, which stops at a noise threshold: not a reference)
        sc.cycles.use_adaptive_sampling = False

    ref_bounces = max(bounces, 8)
    ref_changes = dict(samples=args.reference_samples, denoise=True, denoise_quality="HIGH",
                       max_bounces=ref_bounces)
    if args.reference_scale:
        rw, rh = max(4, int(w * args.reference_scale)), max(4, int(h * args.reference_scale))
        factor = int(round(w / rw))
        ref_what = f"{rw}x{rh} (whole frame, the film frame box-filtered by {factor})"

        def to_ref(pixels):
            small = box_down(pixels, factor) if factor > 1 else pixels
            return small[:rh, :rw]
        ref_changes["resolution"] = (rw, rh)
        ref_tweak = no_adaptive
    else:
        x0, y0, x1, y1 = (float(v) for v in args.reference_crop.split(","))
        if not (0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1):
            ap.error("--reference-crop needs 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1")
        # whole pixels, so the crop holds exactly the film frame's pixels [r0:r1, c0:c1]
        c0, c1, r0, r1 = round(x0 * w), round(x1 * w), round(y0 * h), round(y1 * h)
        ref_what = f"{c1 - c0}x{r1 - r0} crop (columns {c0}-{c1}, rows {r0}-{r1}) of the {w}x{h} frame"

        def to_ref(pixels):
            return pixels[r0:r1, c0:c1]

        def ref_tweak(sc):
            no_adaptive(sc)
            r = sc.render
            r.use_border, r.use_crop_to_border = True, True
            # Blender's border is measured from the bottom left
            r.border_min_x, r.border_max_x = c0 / w, c1 / w
            r.border_min_y, r.border_max_y = 1 - r1 / h, 1 - r0 / h

    ref = None
    key = np.array(repr((Path(args.scene or "").name, Path(args.path).name, args.frame, ref_what,
                         args.reference_samples, ref_bounces, "no adaptive sampling")))
    cache = Path(args.reference_cache) if args.reference_cache else None
    if not args.costs_only:
        if cache is not None and cache.is_file():
            stored = np.load(cache)
            if str(stored["key"]) == str(key):
                ref = stored["ref"]
                print(f"reference {ref_what} {args.reference_samples} spp from {cache}")
        if ref is None:
            t_ref, ref = render("reference", tweak=ref_tweak, **ref_changes)
            print(f"reference {ref_what} {args.reference_samples} spp, denoised HIGH, {ref_bounces} bounces: "
                  f"{t_ref:.1f} s ({cpu['reference']:.1f} CPU s)", flush=True)
            if cache is not None:
                with open(cache, "wb") as f:
                    np.savez(f, key=key, ref=ref)
        cmp = to_ref(px)
        if cmp.shape != ref.shape:
            raise SystemExit(f"the reference is {ref.shape[1]}x{ref.shape[0]} pixels, the film frame's "
                             f"region {cmp.shape[1]}x{cmp.shape[0]}: Blender cropped differently")
        print(f"PSNR {args.quality} vs reference: {psnr(cmp, ref):.2f} dB (goal >= 32 dB; {ref_what})",
              flush=True)

    def variation(label, changes, tweak):
        name = label.replace(" ", "_").replace("=", "").replace(",", "_")
        if args.once:       # one render each (the scene's BVH is already built; a loaded machine)
            t, vpx = render(name, tweak=tweak, **changes)
            c = cpu[name]
        else:
            render(name, tweak=tweak, **changes)        # the first builds what the setting changes
            t, vpx = render(name + "_again", tweak=tweak, **changes)
            c = cpu[name + "_again"]
        against = "" if ref is None else f", vs the reference {psnr(to_ref(vpx), ref):.1f} dB"
        print(f"  {label:27s} {t:6.2f} s per frame ({t / t_film:.2f}x the preset), {c:6.2f} CPU s "
              f"({c / cpu[first]:.2f}x); PSNR vs the preset {psnr(vpx, px):.1f} dB{against}", flush=True)

    def cycles(**kw):
        def tweak(sc):
            for k, v in kw.items():
                if hasattr(sc.cycles, k):
                    setattr(sc.cycles, k, v)
        return tweak

    for spec in args.tries:
        changes, settings = {}, {}
        for item in spec.split(","):
            k, _, v = item.partition("=")
            k, v = k.strip(), v.strip()
            value = {"true": True, "false": False}.get(v.lower(), v)
            if isinstance(value, str):
                try:
                    value = float(v) if "." in v else int(v)
                except ValueError:
                    pass
            if k.startswith("cycles."):
                settings[k[len("cycles."):]] = value
            else:
                changes[k] = value
        variation(spec, changes, cycles(**settings) if settings else None)

    if args.costs or args.costs_only:
        variations = [
            ("the preset", {}, None),          # the same again: how noisy the timing is
            ("no denoise", {"denoise": False}, None),
            ("OIDN FAST", {"denoise_quality": "FAST"}, None),
            ("OIDN BALANCED", {"denoise_quality": "BALANCED"}, None),
            ("prefilter NONE", {}, cycles(denoising_prefilter='NONE')),
            ("prefilter ACCURATE", {}, cycles(denoising_prefilter='ACCURATE')),
            ("half samples", {"samples": max(1, samples // 2)}, None),
            ("double samples", {"samples": samples * 2}, None),
            ("half bounces", {"max_bounces": max(0, bounces // 2)}, None),
            ("double bounces", {"max_bounces": bounces * 2}, None),
            ("no area lights", {"area_lights": False}, None),
            ("no light tree", {}, cycles(use_light_tree=False)),
            ("tile 256", {}, cycles(tile_size=256)),
            ("adaptive sampling", {}, cycles(use_adaptive_sampling=True, adaptive_threshold=0.05)),
            ("no light tree, half bounces", {"max_bounces": max(0, bounces // 2)},
             cycles(use_light_tree=False)),
        ]
        if args.variations:
            wanted = {v.strip() for v in args.variations.split(",")}
            variations = [v for v in variations if v[0] in wanted]
        for label, changes, tweak in variations:
            variation(label, changes, tweak)

    if not args.costs_only:
        # Flicker: the same view rendered at two frames (a still camera) must give the same pixels.
        still = cpath.CameraPath(keyframes=[cpath.Keyframe(frame=1, location=k.location, look_at=k.look_at)
                                            for k in path.keyframes[:1]] +
                                 [cpath.Keyframe(frame=3, location=path.keyframes[0].location,
                                                 look_at=path.keyframes[0].look_at)], fps=path.fps)
        film.apply_path(scene, scene.camera, still)
        fw, fh = (w, h) if args.flicker_full else (max(4, int(w * args.flicker_scale)),
                                                    max(4, int(h * args.flicker_scale)))
        _, a = render("still", frame=1, resolution=(fw, fh))
        _, b = render("still", frame=2, resolution=(fw, fh))
        print(f"flicker (still camera, frames 1 and 2, {fw}x{fh}, the preset's samples and denoiser): "
              f"mean |difference| {np.abs(a - b).mean():.5f}, max {np.abs(a - b).max():.5f} (0 = none)")
        film.apply_path(scene, scene.camera, path)


if __name__ == "__main__":
    main()
