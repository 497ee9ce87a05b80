"""``--path auto`` on every real sample: the generated shot frames the scan and keeps clear of it.

Tiny Workbench renders (64x36, transparent background) through ``render/movie.py`` as users run
it; the scan's share of the frame is the fraction of pixels with alpha above one half.
"""

import numpy as np
import pytest

from conftest import run_movie

# sample -> the least share of the frame the scan covers in every rendered frame (measured: see
# the issue 13 note). The goal is a quarter; below it, and why:
# * the pump (E57 and its PTX copy): one scanner's view of a pump with scattered ceiling
#   fragments; the orbit frames 97 % of the points, which leaves the pump itself 14-16 %;
# * bun000: one range image of the bunny (a face of it), turned round: 19-29 %;
# * libptx: 763 points over 44 m, a format test file; at 64x36 they cover under 1 % (the test
#   still checks that the shot renders and keeps clear).
SAMPLES = {
    "stanford-bunny-mesh/bun_zipper_res2.ply": 0.25,
    "las-autzen/autzen_trim.las": 0.25,
    "las-autzen/autzen_trim.laz": 0.25,
    "stanford-bunny-range/bun000.ply": 0.15,
    "e57-pump/pumpAVisualReferenceImage.e57": 0.12,
    "pump-ptx-pts-derived/pump_stride2.ptx": 0.12,
    "ptx-libptx/points.ptx": 0.0,
}


def alpha_coverage(path):
    import bpy

    img = bpy.data.images.load(str(path))
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return float((px.reshape(-1, 4)[:, 3] > 0.5).mean())


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_auto_path_frames_every_real_sample(shared_data, tmp_path, name):
    pytest.importorskip("bpy")
    out = tmp_path / "film"
    r = run_movie(["--input", shared_data / name, "--path", "auto", "--mode", "mesh",
                   "--simplify-ratio", "1.0", "--engine", "WORKBENCH", "--transparent",
                   "--resolution", "64x36", "--frame-step", "60", "--no-contact-sheet",
                   "--output", out], timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "generated shot auto" in r.stdout
    assert "warning:" not in r.stdout            # the clearance check found no frame too close
    frames = sorted((out / "auto").glob("frame_*.png"))
    assert len(frames) >= 3
    cover = [alpha_coverage(f) for f in frames]
    assert min(cover) >= SAMPLES[name], cover
    assert (out / "auto" / "camera_path.json").is_file()
