"""``--path auto`` on every real sample: the generated shot frames the scan and keeps clear of it.

Tiny Workbench renders (64x36, transparent background) through ``render/movie.py`` as users run
it; the scan's share of the frame is the fraction of pixels with alpha above one half.
"""

import numpy as np
import pytest

from conftest import run_movie
from tests.rooms import inside_l_room, l_room_mesh

# sample -> the least share of the frame the scan must cover in every rendered frame: a quarter, for
# every sample. libptx (a PTX format test file whose dense part is one scanner line along a floor,
# 17 m long and 2 mm wide, plus a 90-point patch 43 m away, its SOURCE.md) held only 8-10 % from
# an orbit that kept the whole line in frame; --path auto now tracks along the line
# (core/shots.tracking), a short stretch at a time, and reaches the quarter like the others.
# An object (a turntable: the bunny) is instead shown whole: no pixel of it on the frame's
# border in any frame, and its extent at least OBJECT_EXTENT of the frame's height or width
# in every frame. Held to a quarter of the frame, the turntable came closer than the whole
# bunny and cropped its ears and feet; whole, a bunny in a 16:9 frame covers 18-23 % of it (the
# mesh), 8-12 % (one range image, seen edge-on in part of the turn).
COVER_GOAL = 0.25
OBJECT = "object"
OBJECT_EXTENT = 0.45
SAMPLES = {
    "stanford-bunny-mesh/bun_zipper_res2.ply": OBJECT,
    "las-autzen/autzen_trim.las": COVER_GOAL,
    "las-autzen/autzen_trim.laz": COVER_GOAL,
    "stanford-bunny-range/bun000.ply": OBJECT,
    "e57-pump/pumpAVisualReferenceImage.e57": COVER_GOAL,
    "pump-ptx-pts-derived/pump_stride2.ptx": COVER_GOAL,
    "ptx-libptx/points.ptx": COVER_GOAL,
}


def alpha_mask(path):
    """(h, w) bool: the pixels of ``path`` the scan covers (alpha above one half)."""
    from addon.blender.film.outputs import image_pixels

    return image_pixels(path)[:, :, 3] > 0.5


def alpha_coverage(path):
    """The share of ``path``'s pixels the scan covers (alpha above one half)."""
    return float(alpha_mask(path).mean())


def whole_and_extent(path):
    """(whether no covered pixel touches the frame's border, the scan's extent as the larger of
    its share of the frame's height and of its width)."""
    mask = alpha_mask(path)
    border = mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return not border, 0.0
    return not border, max((rows[-1] - rows[0] + 1) / mask.shape[0], (cols[-1] - cols[0] + 1) / mask.shape[1])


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
    if SAMPLES[name] == OBJECT:
        framing = [whole_and_extent(f) for f in frames]
        assert all(whole for whole, _ in framing), framing            # nothing cropped
        assert min(extent for _, extent in framing) >= OBJECT_EXTENT, framing
    else:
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
