"""``--path auto`` on every real sample: the generated shot frames the scan and keeps clear of it.

Tiny Workbench renders (64x36, transparent background) through ``render/movie.py`` as users run
it; the scan's share of the frame is the fraction of pixels with alpha above one half.
"""

import pytest

from conftest import run_movie
from tests.rooms import inside_l_room, l_room_mesh

# sample -> the least share of the frame the scan must cover in every rendered frame: a quarter, for
# every sample. libptx (a PTX format test file whose dense part is one scanner line along a floor,
# 17 m long and 2 mm wide, plus a 90-point patch 43 m away, its SOURCE.md) held only 8-10 % from
# an orbit that kept the whole line in frame; --path auto now tracks along the line
# (core/shots.tracking), a short stretch at a time, and reaches the quarter like the others.
COVER_GOAL = 0.25
SAMPLES = {
    "stanford-bunny-mesh/bun_zipper_res2.ply": COVER_GOAL,
    "las-autzen/autzen_trim.las": COVER_GOAL,
    "las-autzen/autzen_trim.laz": COVER_GOAL,
    "stanford-bunny-range/bun000.ply": COVER_GOAL,
    "e57-pump/pumpAVisualReferenceImage.e57": COVER_GOAL,
    "pump-ptx-pts-derived/pump_stride2.ptx": COVER_GOAL,
    "ptx-libptx/points.ptx": COVER_GOAL,
}


def alpha_coverage(path):
    """The share of ``path``'s pixels the scan covers (alpha above one half)."""
    from addon.blender.film.outputs import image_pixels

    return float((image_pixels(path)[:, :, 3] > 0.5).mean())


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
    print(f"{name}: {r.stdout.split('generated shot auto: ')[1].split(',')[0]}; "
          f"coverage {min(cover):.2f}-{max(cover):.2f} over {len(cover)} frames")   # seen with -s
    assert min(cover) >= SAMPLES[name], cover
    assert (out / "auto" / "camera_path.json").is_file()


@pytest.mark.slow
def test_auto_path_walks_through_a_room_without_stations(tmp_path):
    """``--path auto`` on an interior scan without stations renders the free-space walkthrough
    (tests/core/test_shots.py plans it; this renders it in Blender): the camera stays in the
    room, clear of the walls and the pillar, in every sampled frame, and the room fills the
    frames."""
    pytest.importorskip("bpy")
    from conftest import write_ply
    from addon.core import camera_path as cp

    room = tmp_path / "l_room.ply"
    write_ply(room, *l_room_mesh())
    out = tmp_path / "film"
    r = run_movie(["--input", room, "--path", "auto", "--mode", "mesh", "--simplify-ratio", "1.0",
                   "--engine", "WORKBENCH", "--transparent", "--resolution", "64x36",
                   "--frame-step", "24", "--no-contact-sheet", "--output", out], timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "generated shot auto: Walkthrough" in r.stdout and "free space" in r.stdout, r.stdout[-2000:]
    assert "warning:" not in r.stdout            # the clearance check found no frame too close
    path = cp.read_path(out / "auto" / "camera_path.json")
    s = cp.sample_path(path)
    assert inside_l_room(s.locations[:, :2], 0.3).all()    # never in a wall or the pillar
    assert ((s.locations[:, 2] > 0.3) & (s.locations[:, 2] < 2.7)).all()
    frames = sorted((out / "auto").glob("frame_*.png"))
    assert len(frames) >= 3
    cover = [alpha_coverage(f) for f in frames]
    assert min(cover) >= COVER_GOAL, cover
