"""render/movie.py end to end, as a subprocess: tiny renders (48x27, 4 samples, Cycles CPU).

Frames exist, are neither black nor flat, differ as the camera moves; EXR passes and the
header camera matrices match the camera path; arguments parse both ways; a killed render
resumes; two processes share one frame range without rendering a frame twice.
"""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import MOVIE, POINTS_OFFSET, ROOT, TINY, run_movie, write_path

pytestmark = pytest.mark.slow


def png_pixels(path):
    """(h, w, 3) float in 0..1 from an 8-bit RGB PNG (stdlib zlib; filters undone here)."""
    import struct
    import zlib

    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, width = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            width, height, depth, ctype = struct.unpack(">IIBB", body[:10])
            assert depth == 8 and ctype in (2, 6)
            channels = 3 if ctype == 2 else 4
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(height, 1 + width * channels)
    out = np.zeros((height, width * channels), np.int32)
    bpp = channels
    for y in range(height):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        prev = out[y - 1] if y else np.zeros_like(line)
        if f == 0:
            out[y] = line
        elif f == 2:
            out[y] = (line + prev) % 256
        else:
            row = np.zeros_like(line)
            for x in range(len(line)):
                a = row[x - bpp] if x >= bpp else 0
                b = prev[x]
                c = prev[x - bpp] if x >= bpp else 0
                if f == 1:
                    pred = a
                elif f == 3:
                    pred = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
                row[x] = (line[x] + pred) % 256
            out[y] = row
    return out.reshape(height, width, channels)[..., :3] / 255.0


def rendered_frames(stdout):
    return [int(m) for m in re.findall(r"^frame (\d+) ", stdout, re.M)]


def check(result):
    assert result.returncode == 0, f"rc {result.returncode}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


# --------------------------------------------------------------------------- arguments

def test_help_both_ways():
    for dashdash in (False, True):
        r = run_movie(["--help"], via_dashdash=dashdash, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "usage: render/movie.py" in r.stdout and "--frames A-B" in r.stdout


@pytest.mark.parametrize("args, message", [
    (["--frames", "9-3"], "empty frame range"),
    (["--resolution", "big"], "expected WxH"),
    (["--engine", "povray"], "invalid choice"),
    (["--format", "gif"], "invalid choice"),
])
def test_bad_arguments_exit_2(args, message):
    r = run_movie(args, via_dashdash=True, timeout=60)
    assert r.returncode == 2
    assert message in r.stderr


def test_bad_camera_path_names_line_and_field(tmp_path, room_ply):
    bad = tmp_path / "bad.json"
    write_path(bad)
    doc = json.loads(bad.read_text())
    del doc["keyframes"][1]["location"]
    bad.write_text(json.dumps(doc, indent=2))
    r = run_movie(["--input", room_ply, "--path", bad, "--output", tmp_path / "out"] + TINY)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert re.search(r"bad\.json, line \d+: keyframes\[1\]: missing field 'location'", last), r.stderr
    assert not (tmp_path / "out").exists()          # failed before any work


def test_missing_input_is_one_clear_line(tmp_path):
    path = write_path(tmp_path / "p.json")
    r = run_movie(["--input", tmp_path / "nope.ply", "--path", path, "--output", tmp_path / "out"] + TINY)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == f"movie.py: error: {tmp_path / 'nope.ply'}: input not found"


def load_movie_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("scanreel_movie", MOVIE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_defaults_and_dashdash_parsing():
    pytest.importorskip("bpy")
    movie = load_movie_module()
    assert movie.script_args(["movie.py", "--samples", "3"]) == ["--samples", "3"]
    assert movie.script_args(["blender", "-b", "-P", "movie.py", "--", "--samples", "3"]) == ["--samples", "3"]
    demo = movie.options_from_args(movie.build_parser().parse_args([]))
    assert (demo.resolution, demo.samples, demo.mode, demo.format, demo.engine) == \
        ((640, 360), 1, "mesh", "png", "CYCLES")
    assert (demo.denoise, demo.frame_step, demo.device) == (True, 1, "AUTO")
    assert demo.output == ROOT / "out" / "film"
    args = movie.build_parser().parse_args(["--input", "a.ptx", "--frames", "5-9", "--engine", "eevee",
                                            "--resolution", "640x360", "--denoise", "--format", "EXR"])
    opts = movie.options_from_args(args)
    assert (opts.frames, opts.engine, opts.resolution, opts.denoise, opts.format, opts.mode, opts.samples) == \
        ((5, 9), "EEVEE", (640, 360), True, "exr", "both", 10)
    # the presets as tuned with tests/bench/bench_film_quality.py (options.QUALITY)
    assert (demo.denoise_quality, demo.max_bounces, opts.denoise_quality, opts.max_bounces) == \
        ("FAST", 1, "BALANCED", 2)


# --------------------------------------------------------------------------- PNG frames

@pytest.mark.smoke
def test_tiny_png_film(tmp_path, room_ply):
    path = write_path(tmp_path / "walk.json", n_frames=3)
    out = tmp_path / "film"
    r = check(run_movie(["--input", room_ply, "--path", path, "--output", out] + TINY))
    shot = out / "walk"
    frames = sorted(shot.glob("frame_*.png"))
    assert [f.name for f in frames] == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    pixels = [png_pixels(f) for f in frames]
    for px in pixels:
        assert px.shape == (27, 48, 3)
        assert px.mean() > 0.02, "black frame"
        assert px.std() > 0.01, "flat frame"
    for a, b in zip(pixels, pixels[1:]):
        assert np.abs(a - b).mean() > 0.01, "the camera moved but the frames are the same"
    # One progress line per frame with time and ETA, then the summary and a contact sheet.
    assert rendered_frames(r.stdout) == [1, 2, 3]
    assert re.search(r"^frame 2 \(2/3\) [\d.]+ s, ETA \d+m\d\ds$", r.stdout, re.M)
    assert "film done: 1 shot(s), 3 frame(s) rendered" in r.stdout
    sheet = png_pixels(shot / "contact_sheet.png")
    assert sheet.shape[1] > 3 * 48 and sheet.std() > 0.01
    meta = json.loads((shot / "film.json").read_text())
    assert meta["rendered"] == [1, 2, 3] and meta["resolution"] == [48, 27]
    assert not [p.name for p in shot.iterdir() if p.name.startswith(".")]   # no partials, no locks
    # Running again renders nothing and still succeeds.
    again = check(run_movie(["--input", room_ply, "--path", path, "--output", out] + TINY))
    assert rendered_frames(again.stdout) == []
    assert "3 of 3 frames already done" in again.stdout


def test_frames_chunk_and_points_mode(tmp_path, blend_points):
    path = write_path(tmp_path / "pts.json", n_frames=4, offset=POINTS_OFFSET)
    out = tmp_path / "film"
    check(run_movie(["--input", blend_points, "--path", path, "--output", out, "--mode", "points",
                     "--frames", "2-3", "--no-contact-sheet"] + TINY))
    frames = sorted(p.name for p in (out / "pts").glob("frame_*.png"))
    assert frames == ["frame_0002.png", "frame_0003.png"]
    px = png_pixels(out / "pts" / "frame_0002.png")
    assert px.mean() > 0.02 and px.std() > 0.01


def test_workbench_preview(tmp_path, room_ply):
    path = write_path(tmp_path / "wb.json", n_frames=2)
    out = tmp_path / "film"
    check(run_movie(["--input", room_ply, "--path", path, "--output", out, "--engine", "WORKBENCH",
                     "--resolution", "48x27", "--no-contact-sheet"]))
    for f in (1, 2):
        px = png_pixels(out / "wb" / f"frame_{f:04d}.png")
        assert px.mean() > 0.02 and px.std() > 0.01


def test_scan_file_through_the_importer(tmp_path):
    """A PTS scan goes through addon.formats.read and the importer's objects, rendered as points."""
    from conftest import room_geometry

    pos, _, cols = room_geometry(n=60)
    rng = np.random.default_rng(2)
    pts = tmp_path / "room.pts"
    rows = [f"{p[0]:.4f} {p[1]:.4f} {p[2]:.4f} {rng.integers(-1500, 1500)} {c[0]} {c[1]} {c[2]}"
            for p, c in zip(pos, cols)]
    pts.write_text(f"{len(rows)}\n" + "\n".join(rows) + "\n")
    path = write_path(tmp_path / "scan.json", n_frames=2)
    out = tmp_path / "film"
    r = check(run_movie(["--input", pts, "--path", path, "--output", out, "--mode", "points",
                         "--no-contact-sheet"] + TINY))
    assert re.search(r"read room\.pts: [\d,]+ points", r.stdout)
    for f in (1, 2):
        px = png_pixels(out / "scan" / f"frame_{f:04d}.png")
        assert px.mean() > 0.02 and px.std() > 0.01


def test_demo_chain_scan_mesh_simplify_render(tmp_path):
    """The default pipeline on a small demo scan: simulate -> PTX -> import -> mesh -> simplify -> render."""
    pytest.importorskip("addon.core.scanmesh")
    out = tmp_path / "film"
    r = check(run_movie(["--demo-points", "20000", "--path", ROOT / "camera_paths" / "aisle_walk.json",
                         "--frames", "1-2", "--frame-step", "1", "--output", out, "--no-contact-sheet"] + TINY,
                        env={"SCANREEL_CACHE": str(tmp_path / "cache")}, timeout=300))
    assert "demo scan:" in r.stdout and "meshed theatre" in r.stdout and "simplified theatre" in r.stdout
    for f in (1, 2):
        px = png_pixels(out / "aisle_walk" / f"frame_{f:04d}.png")
        assert px.mean() > 0.02 and px.std() > 0.01


# --------------------------------------------------------------------------- EXR

def expected_matrices(path_file, frame, width, height):
    """worldToCamera / worldToNDC (column-vector form) from the path alone (numpy only)."""
    from addon.core import camera_path as cp
    from addon.core.rotation import quaternions_to_matrices

    s = cp.sample_path(cp.read_path(path_file), frames=[frame])
    m = np.eye(4)
    m[:3, :3] = quaternions_to_matrices(s.rotations)[0]
    m[:3, 3] = s.locations[0]
    w2c = np.diag([1.0, 1.0, -1.0, 1.0]) @ np.linalg.inv(m)
    return w2c, s.lens[0]


@pytest.mark.smoke
def test_exr_passes_and_camera_header(tmp_path, room_ply):
    OpenEXR = pytest.importorskip("OpenEXR")
    path = write_path(tmp_path / "exr.json", n_frames=2)
    out = tmp_path / "film"
    check(run_movie(["--input", room_ply, "--path", path, "--output", out, "--format", "exr",
                     "--no-contact-sheet"] + TINY))
    for frame in (1, 2):
        f = OpenEXR.File(str(out / "exr" / f"frame_{frame:04d}.exr"), separate_channels=True)
        channels, headers = {}, []
        for part in f.parts:
            headers.append(part.header)
            channels.update(part.channels)
        names = set(channels)
        assert {"ViewLayer.Combined.R", "ViewLayer.Depth.Z", "ViewLayer.Normal.X"} <= names, names
        depth = np.asarray(channels["ViewLayer.Depth.Z"].pixels)
        assert depth.shape == (27, 48)
        assert 0.3 < np.median(depth) < 10                   # inside a 6 x 4 x 3 m room
        beauty = np.asarray(channels["ViewLayer.Combined.R"].pixels)
        assert beauty.mean() > 0.005 and beauty.std() > 0.001
        for header in headers:                               # every part carries them
            w2c_stored = np.asarray(header["worldToCamera"], np.float64)
            w2ndc_stored = np.asarray(header["worldToNDC"], np.float64)
            assert w2c_stored.shape == (4, 4) and w2ndc_stored.shape == (4, 4)
        w2c_expected, lens = expected_matrices(path, frame, 48, 27)
        # Imath stores row-vector matrices: the transpose of the column-vector form.
        np.testing.assert_allclose(w2c_stored.T, w2c_expected, atol=1e-4)
        # The look-at target projects to the image centre; +z is in front (OpenEXR camera space).
        target = np.array(json.loads(Path(path).read_text())["keyframes"][0 if frame == 1 else -1]["look_at"] + [1.0])
        cam = w2c_stored.T @ target
        assert cam[2] > 0
        ndc = target @ w2ndc_stored
        ndc = ndc[:2] / ndc[3]
        np.testing.assert_allclose(ndc, [0.5, 0.5], atol=1e-4)
        # A point right and up of the target in camera space lands right and *up* (y down in NDC).
        probe_cam = np.array([0.5, 0.3, cam[2], 1.0])
        probe_world = np.linalg.inv(w2c_stored.T) @ probe_cam
        p = probe_world @ w2ndc_stored
        x, y = p[:2] / p[3]
        sensor_half = 18.0                                   # 36 mm sensor, horizontal fit
        assert x == pytest.approx(0.5 + 0.5 * (0.5 / cam[2]) * lens / sensor_half, abs=1e-3)
        assert y == pytest.approx(0.5 - 0.5 * (0.3 / cam[2]) * lens / sensor_half * 48 / 27, abs=1e-3)
        assert headers[0]["scanreel_frame"] == frame


# --------------------------------------------------------------------------- MP4

def test_mp4(tmp_path, room_ply):
    path = write_path(tmp_path / "mov.json", n_frames=4)
    out = tmp_path / "film"
    r = check(run_movie(["--input", room_ply, "--path", path, "--output", out, "--format", "mp4"] + TINY))
    movie = out / "mov" / "mov.mp4"
    data = movie.read_bytes()
    assert data[4:8] == b"ftyp" and b"avc1" in data[:4096]
    assert len(sorted((out / "mov").glob("frame_*.png"))) == 4
    assert "encoding mov.mp4" in r.stdout
    assert not list((out / "mov").glob(".mp4-*"))


def test_mp4_joins_the_shots_into_one_film(tmp_path, room_ply, blender):
    first = write_path(tmp_path / "first.json", n_frames=3)
    second = write_path(tmp_path / "second.json", n_frames=2)
    out = tmp_path / "film"
    r = check(run_movie(["--input", room_ply, "--path", first, second, "--output", out,
                         "--format", "mp4"] + TINY))
    assert (out / "first" / "first.mp4").is_file() and (out / "second" / "second.mp4").is_file()
    # the shots' movies joined without encoding again: the film holds their compressed frames
    assert "joined film.mp4 (5 frames from 2 shots, the shots' movies without re-encoding)" in r.stdout
    from addon.formats.mp4_join import _Part
    assert _Part(out / "film.mp4").media == (_Part(out / "first" / "first.mp4").media
                                            + _Part(out / "second" / "second.mp4").media)
    clip = blender.data.movieclips.load(str(out / "film.mp4"))
    try:
        assert clip.frame_duration == 5 and tuple(clip.size) == (48, 26)   # H.264 needs even sizes
    finally:
        blender.data.movieclips.remove(clip)


def test_film_mp4_is_encoded_from_the_frames_when_the_movies_cannot_be_joined(tmp_path, clean_scene):
    """A shot movie the join refuses (here not an MP4 at all) leaves the film to the encoder:
    film.mp4 is encoded from the shots' frames, in order, and is complete."""
    from types import SimpleNamespace

    from addon.blender.film import outputs, run

    reports, paths = [], []
    for name, n in (("first", 3), ("second", 2)):
        folder = tmp_path / name
        folder.mkdir()
        for f in range(1, n + 1):
            rgb = np.full((26, 48, 3), 0.2 * f, np.float32)
            outputs.save_png(rgb, folder / f"frame_{f:04d}.png")
        movie = folder / f"{name}.mp4"
        movie.write_bytes(b"not a movie")
        reports.append(SimpleNamespace(movie=movie, out_dir=folder))
        paths.append(SimpleNamespace(frame_range=(1, n), fps=24.0))
    lines = []
    film = run._encode_whole_film(reports, paths, 1, tmp_path / "film.mp4", lines.append)
    assert film == tmp_path / "film.mp4"
    assert lines == ["encoding film.mp4 (5 frames from 2 shots)"]
    clip = clean_scene.data.movieclips.load(str(film))
    try:
        assert clip.frame_duration == 5 and tuple(clip.size) == (48, 26)
    finally:
        clean_scene.data.movieclips.remove(clip)


# --------------------------------------------------------------------------- resume and sharing

def _start(args):
    cmd = [sys.executable, str(MOVIE)] + [str(a) for a in args]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_resume_after_kill(tmp_path, room_ply):
    n = 20
    path = write_path(tmp_path / "kill.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"] + TINY
    shot = out / "kill"
    proc = _start(args)
    try:
        deadline = time.time() + 90
        while time.time() < deadline and len(list(shot.glob("frame_*.png"))) < 2:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = sorted(shot.glob("frame_*.png"))
    assert 2 <= len(done) < n, "the render finished before it could be killed; make frames slower"
    for f in done:                                       # whatever exists under a final name is whole
        assert png_pixels(f).shape == (27, 48, 3)
    r = check(run_movie(args))
    assert f"{len(done)} of {n} frames already done" in r.stdout
    again = rendered_frames(r.stdout)
    assert sorted(again) == sorted(set(range(1, n + 1)) - {int(f.stem[-4:]) for f in done})
    assert len(list(shot.glob("frame_*.png"))) == n
    assert not [p.name for p in shot.iterdir() if p.name.startswith(".")]


def test_two_processes_share_a_range(tmp_path, room_ply):
    n = 16
    path = write_path(tmp_path / "two.json", n_frames=n)
    out = tmp_path / "film"
    args = ["--input", room_ply, "--path", path, "--output", out, "--no-contact-sheet"] + TINY
    procs = [_start(args), _start(args)]
    outputs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=180)
        assert p.returncode == 0, stderr[-2000:]
        outputs.append(rendered_frames(stdout))
    a, b = outputs
    assert not set(a) & set(b), f"frames rendered twice: {set(a) & set(b)}"
    assert sorted(a + b) == list(range(1, n + 1)), "frames missing"
    assert len(list((out / "two").glob("frame_*.png"))) == n
    # Started together, both get work (each frame takes about as long as a process start).
    assert a and b, f"one process rendered everything: {a} / {b}"


def test_background_compile_only_for_films_that_mesh_a_scan(tmp_path):
    """The simplifier's background compile costs a core for a minute on a fresh install: it is
    started for the demo and scan inputs, never for meshes or a .blend (nothing to simplify)."""
    movie = load_movie_module()
    mesh_ply, scan_ply = tmp_path / "room.ply", tmp_path / "scan.ply"
    mesh_ply.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                         b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                         b"end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    scan_ply.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                         b"property float z\nend_header\n0 0 0\n")
    assert movie.needs_meshing([])                                   # the demo theatre
    assert movie.needs_meshing(["site.ptx"]) and movie.needs_meshing([str(scan_ply)])
    assert movie.needs_meshing(["model.obj", "site.e57"])
    assert not movie.needs_meshing([str(mesh_ply), "model.obj", "scene.blend", "a.GLB"])
