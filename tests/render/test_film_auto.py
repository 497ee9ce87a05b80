"""``--path auto`` on every real sample: the generated shot frames the scan and keeps clear of it.

Tiny Workbench renders (64x36, transparent background) through ``render/movie.py`` as users run
it; the scan's share of the frame is the fraction of pixels with alpha above one half.
"""

import numpy as np
import pytest

from conftest import run_movie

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
    print(f"{name}: {r.stdout.split('generated shot auto: ')[1].split(',')[0]}; "
          f"coverage {min(cover):.2f}-{max(cover):.2f} over {len(cover)} frames")   # seen with -s
    assert min(cover) >= SAMPLES[name], cover
    assert (out / "auto" / "camera_path.json").is_file()


def l_room_mesh(spacing=0.15):
    """An L-shaped room 3 m high as a grey triangle mesh, with no stations: a 12 x 4 m hall
    (x 0..12, y 0..4), a 4 x 8 m wing off its far end (x 8..12, y 4..12) and a 1 m pillar in the
    hall at x 5..6, y 1.5..2.5 (the room of tests/core/test_shots.py's free-space walk).

    Returns positions (v, 3) float64, triangles (m, 3) int64, colours (v, 3) uint8.
    """
    sheets = [((0, 0, 0), (12, 0, 0), (0, 4, 0)), ((8, 4, 0), (4, 0, 0), (0, 8, 0)),       # floor
              ((0, 0, 3), (12, 0, 0), (0, 4, 0)), ((8, 4, 3), (4, 0, 0), (0, 8, 0))]       # ceiling
    outline = [(0, 0), (12, 0), (12, 12), (8, 12), (8, 4), (0, 4), (0, 0)]
    pillar = [(5, 1.5), (6, 1.5), (6, 2.5), (5, 2.5), (5, 1.5)]
    for ring in (outline, pillar):
        for a, b in zip(ring, ring[1:]):
            sheets.append(((a[0], a[1], 0), (b[0] - a[0], b[1] - a[1], 0), (0, 0, 3)))
    pos, tris, cols = [], [], []
    base = 0
    for k, (o, eu, ev) in enumerate(sheets):
        eu, ev = np.asarray(eu, float), np.asarray(ev, float)
        nu = max(2, int(np.ceil(np.linalg.norm(eu) / spacing)) + 1)
        nv = max(2, int(np.ceil(np.linalg.norm(ev) / spacing)) + 1)
        uu, vv = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="ij")
        pos.append(np.asarray(o, float) + uu.reshape(-1, 1) * eu + vv.reshape(-1, 1) * ev)
        a = (np.arange(nu - 1)[:, None] * nv + np.arange(nv - 1)).ravel()
        quads = np.column_stack([a, a + nv, a + nv + 1, a + 1]) + base
        tris.append(np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        cols.append(np.full((nu * nv, 3), 90 + 20 * (k % 6), np.uint8))
        base += nu * nv
    return np.concatenate(pos), np.concatenate(tris), np.concatenate(cols)


def _inside_l_room(xy, margin):
    x, y = xy[:, 0], xy[:, 1]
    hall = (x > margin) & (x < 12 - margin) & (y > margin) & (y < 4 - margin)
    wing = (x > 8 + margin) & (x < 12 - margin) & (y > margin) & (y < 12 - margin)
    pillar = (x > 5 - margin) & (x < 6 + margin) & (y > 1.5 - margin) & (y < 2.5 + margin)
    return (hall | wing) & ~pillar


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
    assert _inside_l_room(s.locations[:, :2], 0.3).all()    # never in a wall or the pillar
    assert ((s.locations[:, 2] > 0.3) & (s.locations[:, 2] < 2.7)).all()
    frames = sorted((out / "auto").glob("frame_*.png"))
    assert len(frames) >= 3
    cover = [alpha_coverage(f) for f in frames]
    assert min(cover) >= COVER_GOAL, cover
