"""``--path auto`` on every real sample: the generated shot frames the scan and keeps clear of it.

Tiny Workbench renders (64x36, transparent background) through ``render/movie.py`` as users run
it; the scan's share of the frame is the fraction of pixels with alpha above one half.
"""

import numpy as np
import pytest

from conftest import run_movie

# sample -> the least share of the frame the scan must cover in every rendered frame. The goal is a
# quarter, for every sample that has a surface to show (measured 0.30-1.0 with the shots framed by
# the coverage estimate, core/shots.cover_distance). The exception, and why:
# * libptx: a PTX format test file whose 763 points are one scanner line along a floor, 17 m
#   long, plus a 0.3 m patch 44 m away (its SOURCE.md). The mesher cannot surface it, so the film
#   shows the points as discs of their footprint; a line of them covers 8-10 % of a 16:9 frame
#   from the nearest clear orbit. It stays in the test so the sparse-cloud path (points shown in
#   --mode mesh, the line framed rather than the void between the patches) keeps working.
COVER_GOAL = 0.25
SAMPLES = {
    "stanford-bunny-mesh/bun_zipper_res2.ply": COVER_GOAL,
    "las-autzen/autzen_trim.las": COVER_GOAL,
    "las-autzen/autzen_trim.laz": COVER_GOAL,
    "stanford-bunny-range/bun000.ply": COVER_GOAL,
    "e57-pump/pumpAVisualReferenceImage.e57": COVER_GOAL,
    "pump-ptx-pts-derived/pump_stride2.ptx": COVER_GOAL,
    "ptx-libptx/points.ptx": 0.05,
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
