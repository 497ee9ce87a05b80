"""Camera path schema 2 (coordinates relative to the scan), generated shots and clearance."""

import json

import numpy as np
import pytest

from addon.core import camera_path as cp
from addon.core import shots
from addon.formats import read
from tests.rooms import inside_l_room, l_room_points

SAMPLES = {
    "e57-pump/pumpAVisualReferenceImage.e57": "site",
    "pump-ptx-pts-derived/pump_stride2.ptx": "site",
    "ptx-libptx/points.ptx": "line",
    "stanford-bunny-mesh/bun_zipper.ply": "object",
    "stanford-bunny-range/bun000.ply": "object",
    "las-autzen/autzen_trim.las": "aerial",
    "las-autzen/autzen_trim.laz": "aerial",
}


def _doc(**top):
    doc = {"scanreel_camera_path": 2, "keyframes": [
        {"frame": 1, "location": [0.0, 0.0, 1.0], "look_at": [0.5, 0.5, 0.5]},
        {"frame": 10, "location": [1.0, 1.0, 1.0], "look_at": [0.5, 0.5, 0.5]}]}
    doc.update(top)
    return doc


def test_v2_bounds_space_resolves_onto_the_box():
    path = cp.parse_path(_doc(space="bounds"))
    assert not path.is_resolved
    with pytest.raises(cp.CameraPathError, match="resolve"):
        cp.sample_path(path)
    site = cp.SiteFrame(np.array([10.0, 20.0, 0.0]), np.array([14.0, 30.0, 2.0]))
    resolved = cp.resolve_path(path, site)
    np.testing.assert_allclose(resolved.keyframes[0].location, [10, 20, 2])
    np.testing.assert_allclose(resolved.keyframes[1].look_at, [12, 25, 1])
    assert cp.sample_path(resolved).locations.shape == (10, 3)


def test_v2_station_and_marker_spaces_and_unknown_names():
    doc = _doc()
    doc["keyframes"][0]["space"] = "station:north"
    doc["keyframes"][1]["look_at_space"] = "marker:statue"
    doc["keyframes"][1]["look_at"] = [0.0, 0.0, 0.0]
    path = cp.parse_path(doc)
    site = cp.SiteFrame(np.zeros(3), np.ones(3), {"north": np.array([5.0, 5.0, 1.5])},
                        {"statue": np.array([2.0, 3.0, 0.0])})
    r = cp.resolve_path(path, site)
    np.testing.assert_allclose(r.keyframes[0].location, [5, 5, 2.5])
    np.testing.assert_allclose(r.keyframes[1].look_at, [2, 3, 0])
    with pytest.raises(cp.CameraPathError, match="no station named 'north'.*known: south"):
        cp.resolve_path(path, cp.SiteFrame(np.zeros(3), np.ones(3), {"south": np.zeros(3)}, {}))


def test_v2_fields_are_unknown_in_v1_and_bad_spaces_are_named(tmp_path):
    with pytest.raises(cp.CameraPathError, match="unknown field 'space'"):
        cp.parse_path(_doc(space="bounds", scanreel_camera_path=1))
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(_doc(space="box"), indent=1))
    with pytest.raises(cp.CameraPathError, match=r"line \d+: field 'space' must be"):
        cp.read_path(f)


def test_site_paths_are_written_as_v1_and_relative_ones_as_v2():
    v1 = cp.parse_path(_doc(scanreel_camera_path=1))
    assert cp.path_to_dict(v1)[cp.SCHEMA_KEY] == 1
    rel = cp.parse_path(_doc(space="bounds"))
    doc = cp.path_to_dict(rel)
    assert doc[cp.SCHEMA_KEY] == 2 and doc["space"] == "bounds"
    again = cp.parse_path(json.loads(cp.path_to_json(rel)))
    assert again.space == "bounds"


def test_bundled_v1_paths_read_and_sample_unchanged():
    from pathlib import Path
    for f in sorted((Path(__file__).parents[2] / "camera_paths").glob("*.json")):
        path = cp.read_path(f)
        assert path.is_resolved
        cp.sample_path(path)


def _box_room(n=20000, seed=0):
    """Points on the walls, floor and ceiling of a 10 x 6 x 3 m room."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 3)) * [10, 6, 3]
    face = rng.integers(0, 6, n)
    u[face == 0, 0] = 0
    u[face == 1, 0] = 10
    u[face == 2, 1] = 0
    u[face == 3, 1] = 6
    u[face == 4, 2] = 0
    u[face == 5, 2] = 3
    return u


def test_classify_and_auto_shot_kinds():
    room = _box_room()
    inside = shots.make_site(room, {"a": [2.0, 3.0, 1.5], "b": [8.0, 3.0, 1.5]})
    assert shots.classify(inside) == "interior"
    assert shots.auto_shot(inside).name == "Walkthrough"
    ball = np.random.default_rng(1).normal(size=(5000, 3)) * 0.1
    assert shots.classify(shots.make_site(ball)) == "object"
    assert shots.auto_shot(shots.make_site(ball)).name == "Turntable"
    xy = np.random.default_rng(2).random((5000, 2)) * [800, 400]
    terrain = np.column_stack([xy, 5 * np.sin(xy[:, 0] / 50)])
    assert shots.classify(shots.make_site(terrain)) == "aerial"
    assert shots.auto_shot(shots.make_site(terrain)).name == "Flyover"
    # a closed room without stations is an interior too (walked through its free space);
    # an open scan (the room without its ceiling and two walls) is a site, orbited
    assert shots.classify(shots.make_site(room)) == "interior"
    assert shots.auto_shot(shots.make_site(room)).name == "Walkthrough"
    open_room = room[(room[:, 2] < 2.99) & (room[:, 0] > 0.01) & (room[:, 1] > 0.01)]
    assert shots.classify(shots.make_site(open_room)) == "site"
    assert shots.auto_shot(shots.make_site(open_room)).name == "Orbit"


def _scan_line(seed=8):
    """A scanner line along a floor (17 m along x from x = 10, rising 0.5 m over its last metre
    as it meets a wall), points 1 cm apart near the scanner and 10 cm apart at the far end
    (a 20-60 cm gap-strewn tail beyond x = 24), plus a 90-point patch 43 m away: libptx's
    shape (tests/render/test_film_auto.py renders the real one)."""
    rng = np.random.default_rng(seed)
    x = 10.0 + np.cumsum(np.linspace(0.01, 0.1, 600))               # spacing grows away from it
    x = x[x < 24.0]
    tail = 24.0 + np.cumsum(rng.uniform(0.2, 0.6, 6))
    x = np.concatenate([x, tail[tail < 27.0]])
    z = -2.8 + 0.5 * np.clip(x - 26.0, 0.0, 1.0) + rng.normal(0, 0.002, len(x))
    line = np.column_stack([x, -28.0 + 0.23 * (x - 10.0), z])
    patch = rng.normal(size=(90, 3)) * 0.1 + [-16.0, -5.0, 1.0]
    return np.concatenate([line, patch]), len(line)


def test_a_long_thin_scan_is_tracked_along_its_dense_part():
    pts, n_line = _scan_line()
    site = shots.make_site(pts, {"s0": [8.0, -30.0, 0.15]})
    assert shots.is_line(site) and shots.classify(site) == "line"
    path = shots.auto_shot(site)
    assert path.name == "Tracking" and path.lens == 85.0
    assert shots.check_clearance(path, site).ok
    s = cp.sample_path(path)
    from addon.core.rotation import quaternions_to_matrices
    view = -quaternions_to_matrices(s.rotations)[:, :, 2]
    line = pts[:n_line]
    # every frame looks down at the line, at a point on it (never at the patch 43 m away or the
    # void between them), from its scanner's side
    for loc, v in zip(s.locations, view):
        rel = line - loc
        along = rel @ v
        off = np.linalg.norm(rel - along[:, None] * v, axis=1)
        assert off.min() < 0.05 and along[np.argmin(off)] > 0
    assert (view[:, 2] < -0.9).all()                       # nearly straight down
    assert (s.locations[:, 1] < line[:, 1].max()).all()
    # the camera travels along the dense part only: not over the gap-strewn tail
    assert s.locations[:, 0].min() < 11.0 and 18.0 < s.locations[:, 0].max() < 24.0
    assert np.ptp(np.linalg.norm(s.locations - _nearest_on(line, s.locations), axis=1)) < 0.05
    # the scan fills the frame (estimated, squares half its discs' size) all along
    assert min(_estimated_cover(site, path)) >= 0.15
    # a compact site, an object and a slab are not lines
    assert not shots.is_line(shots.make_site(_box_room()))
    assert not shots.is_line(shots.make_site(np.random.default_rng(1).normal(size=(5000, 3))))


def _nearest_on(points, locations):
    """(k, 3) the point of ``points`` nearest each of ``locations``."""
    d = ((locations[:, None, :] - points[None, :, :]) ** 2).sum(-1)
    return points[np.argmin(d, axis=1)]


def test_walkthrough_passes_the_stations_and_keeps_clear():
    site = shots.make_site(_box_room(), {"a": [2.0, 3.0, 1.5], "b": [8.0, 3.0, 1.5], "c": [5.0, 3.0, 1.5]})
    path = shots.walkthrough(site)
    loc = [k.location for k in path.keyframes]
    np.testing.assert_allclose(loc, [[2, 3, 1.5], [5, 3, 1.5], [8, 3, 1.5]])   # walking order
    assert shots.check_clearance(path, site).ok


def test_clearance_names_the_frames_through_a_wall():
    room = _box_room()
    site = shots.make_site(room)
    path = cp.CameraPath(keyframes=[
        cp.Keyframe(frame=1, location=np.array([5.0, 3.0, 1.5]), look_at=np.array([12.0, 3.0, 1.5])),
        cp.Keyframe(frame=21, location=np.array([15.0, 3.0, 1.5]), look_at=np.array([22.0, 3.0, 1.5]))],
        interpolation="LINEAR")
    report = shots.check_clearance(path, site)
    assert not report.ok
    bad = set(report.too_close.tolist())
    assert 11 in bad and 1 not in bad and 21 not in bad      # the wall at x = 10 is at frame 11
    assert "frame(s):" in report.message("shot") and "11" in report.message("shot")


def test_clearance_is_exact_below_the_limit():
    pts = np.random.default_rng(3).random((60000, 3))
    q = np.random.default_rng(4).random((50, 3)) * 1.2 - 0.1
    exact = np.sqrt(((q[:, None] - pts[None]) ** 2).sum(-1)).min(1)
    got = shots.clearance(q, pts, exact_below=0.05)
    close = exact < 0.05
    np.testing.assert_allclose(got[close], exact[close])
    assert (got >= exact - 1e-12).all()


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_auto_shot_on_real_samples_fits_and_keeps_clear(shared_data, name):
    scan_set = read(shared_data / name)
    site = shots.site_from_scan_set(scan_set)
    assert shots.classify(site) == SAMPLES[name]
    path = shots.auto_shot(site)
    assert shots.check_clearance(path, site).ok
    assert cp.outside_fraction(path, site.frame()) == 0.0
    # saved and read back, the shot is the same
    again = cp.parse_path(json.loads(cp.path_to_json(path)))
    np.testing.assert_allclose(cp.sample_path(again).locations, cp.sample_path(path).locations, atol=1e-5)
    # the scan's centre is in front of the camera at every frame
    s = cp.sample_path(path)
    from addon.core.rotation import quaternions_to_matrices
    view = -quaternions_to_matrices(s.rotations)[:, :, 2]
    to_centre = site.centre - s.locations
    assert ((view * to_centre).sum(1) > 0).all()


def test_other_sites_paths_are_flagged_outside():
    theatre_path = cp.read_path(__import__("pathlib").Path(__file__).parents[2] / "camera_paths" / "aisle_walk.json")
    bunny_box = cp.SiteFrame(np.array([-0.1, 0.0, -0.1]), np.array([0.1, 0.2, 0.1]))
    assert cp.outside_fraction(theatre_path, bunny_box) == 1.0


def test_v1_paths_sample_the_same_after_a_round_trip_through_v2_bounds():
    """A bundled (v1, site) path rewritten in the unit cube of the theatre's box and resolved back
    gives the same camera at every frame, and the v1 file itself samples as before."""
    from pathlib import Path
    src = Path(__file__).parents[2] / "camera_paths" / "aisle_walk.json"
    v1 = cp.read_path(src)
    site = cp.SiteFrame(np.array([-10.0, 0.0, 0.0]), np.array([10.0, 26.0, 12.0]))
    doc = cp.path_to_dict(v1)
    assert doc[cp.SCHEMA_KEY] == 1                      # site-only paths stay version 1
    doc[cp.SCHEMA_KEY] = 2
    doc["space"] = "bounds"
    for key in doc["keyframes"]:
        key["location"] = site.from_site("bounds", key["location"]).tolist()
        key["look_at"] = site.from_site("bounds", key["look_at"]).tolist()
    v2 = cp.resolve_path(cp.parse_path(json.loads(json.dumps(doc))), site)
    a, b = cp.sample_path(v1), cp.sample_path(v2)
    np.testing.assert_allclose(b.locations, a.locations, atol=1e-9)
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-9)
    np.testing.assert_allclose(b.lens, a.lens)


def test_demo_theatre_bundled_and_auto_paths_keep_clear():
    """The demo film's three bundled paths and the auto shot (a walkthrough: the theatre was
    scanned from inside) pass the clearance check against the simulated scan."""
    from pathlib import Path

    from addon.core.demo import simulate_demo

    scan_set = simulate_demo(n_points=60_000).scan_set
    site = shots.site_from_scan_set(scan_set, hint=None)
    site.stations = {sc.name: sc.origin for sc in scan_set.scans}      # simulated: real scanner origins
    assert shots.classify(site) == "interior"
    auto = shots.auto_shot(site)
    assert auto.name == "Walkthrough"
    for path in [auto] + [cp.read_path(f) for f in sorted((Path(__file__).parents[2] / "camera_paths").glob("*.json"))]:
        report = shots.check_clearance(path, site)
        assert report.ok, report.message(path.name)


def _plane(side=2.0, n=120, z=0.0):
    u = np.linspace(-side / 2, side / 2, n)
    x, y = np.meshgrid(u, u)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


def test_frame_coverage_matches_a_square_seen_head_on_and_edge_on():
    sq = _plane()                               # 2 x 2 m in z = 0, normal +Z
    fp = shots.point_footprints(sq)
    nrm = shots.point_normals(sq)
    assert np.allclose(np.abs(nrm[:, 2]), 1.0)
    th, tv = shots._tan_half_fov(35.0, 16 / 9)
    for d in (3.0, 5.0, 9.0):
        got = shots.frame_coverage(sq, fp, [0, 0, d], [0, 0, 0], 35.0, normals=nrm)
        want = min(1.0, 2.0 / (2 * d * th)) * min(1.0, 2.0 / (2 * d * tv))
        assert got == pytest.approx(want, rel=0.1, abs=0.01), d
    edge = shots.frame_coverage(sq, fp, [5.0, 0, 0.0], [0, 0, 0], 35.0, normals=nrm)
    assert edge < 0.05                          # a surface seen edge-on covers next to nothing
    behind = shots.frame_coverage(sq, fp, [0, 0, 5.0], [0, 0, 10.0], 35.0, normals=nrm)
    assert behind == 0.0


def test_dense_core_drops_far_fragments_and_keeps_the_subject():
    rng = np.random.default_rng(5)
    subject = rng.normal(size=(20000, 3)) * 0.5
    sliver = rng.normal(size=(2000, 3)) * 0.05 + [40.0, 0.0, 0.0]      # 9 % of the points, 40 m off
    dust = rng.uniform(-20, 20, (300, 3))                                  # scattered fragments
    pts = np.concatenate([subject, sliver, dust])
    keep = shots.dense_core(pts)
    assert keep[:20000].mean() > 0.9            # all but the thin tails of the blob
    assert not keep[20000:22000].any()
    assert keep[22000:].mean() < 0.2
    site = shots.make_site(pts)
    assert np.linalg.norm(site.centre) < 0.2        # the view is aimed at the subject
    # two subjects of equal weight far apart are both kept
    two = np.concatenate([subject, subject + [40.0, 0.0, 0.0]])
    both = shots.dense_core(two)
    assert both[:20000].mean() > 0.9 and both[20000:].mean() > 0.9


def _estimated_cover(site, path):
    from addon.core.rotation import quaternions_to_matrices
    s = cp.sample_path(path)
    view = -quaternions_to_matrices(s.rotations)[:, :, 2]
    return [shots.frame_coverage(site.points, site.footprints, s.locations[i], s.locations[i] + view[i],
                                 path.lens, normals=site.normals) for i in range(0, len(s.frames), 12)]


def test_generated_shots_fill_the_frame_and_a_one_sided_scan_gets_an_arc():
    rng = np.random.default_rng(6)
    ball = rng.normal(size=(20000, 3))
    ball = 0.1 * ball / np.linalg.norm(ball, axis=1, keepdims=True)       # a 20 cm sphere shell
    site = shots.make_site(ball)
    path = shots.turntable(site)
    assert "full turn" in path.description
    assert min(_estimated_cover(site, path)) >= shots.COVER_GOAL - 0.02
    assert shots.check_clearance(path, site).ok
    # a flat 2 x 2 m wall standing in x = 0 (one range image seen from +x): edge-on from +-y
    wall = _plane()[:, [2, 0, 1]]
    site = shots.make_site(wall)
    path = shots.orbit(site, elevation=10.0)
    assert "90 degrees" in path.description
    s = cp.sample_path(path)
    d = s.locations[:, :2] - site.centre[:2]
    along_x = np.abs(d[:, 0]) / np.linalg.norm(d, axis=1)
    assert along_x.min() > 0.6                   # the arc faces the wall, never edge-on
    assert min(_estimated_cover(site, path)) >= 0.3
    assert shots.check_clearance(path, site).ok


def test_a_turntable_keeps_the_whole_object_in_frame_thin_parts_too():
    """An object with a thin part (a sphere with an ear: 2 % of its points on a rod above it,
    as the Stanford bunny's ears) stays whole in every frame of the turn: the site orbit's
    cover goal and dense-part fit cropped the bunny's ears and feet."""
    from addon.core.rotation import quaternions_to_matrices

    rng = np.random.default_rng(3)
    ball = rng.normal(size=(20000, 3))
    ball = 0.1 * ball / np.linalg.norm(ball, axis=1, keepdims=True)
    ear = np.c_[np.full(400, 0.03), np.zeros(400), np.linspace(0.1, 0.22, 400)] + rng.normal(0, 0.002, (400, 3))
    pts = np.concatenate([ball, ear])
    site = shots.make_site(pts)
    path = shots.turntable(site)
    s = cp.sample_path(path)
    axes = quaternions_to_matrices(s.rotations)
    th = shots.SENSOR_WIDTH / 2 / path.lens
    tv = th * 9 / 16
    for k in range(0, len(s.frames), 6):
        rel = pts - s.locations[k]
        depth = rel @ -axes[k][:, 2]
        x, y = np.abs(rel @ axes[k][:, 0]) / depth, np.abs(rel @ axes[k][:, 1]) / depth
        inside = (depth > 0) & (x <= th) & (y <= tv)
        assert inside.mean() >= 0.995 and inside[-400:].mean() >= 0.94, (k, inside.mean())
        assert y.max() > 0.7 * tv or x.max() > 0.7 * th        # and it still fills the frame


def test_free_space_walk_through_a_room_without_stations():
    """No stations: the walk is planned through the room's free space, at eye height, from one
    end of the L to the other, round the pillar, and passes the clearance check."""
    pts = l_room_points()
    site = shots.make_site(pts)
    space = shots.free_space(site)
    assert space.eye == pytest.approx(1.5, abs=0.05)        # half the 3 m room (under 1.6 m)
    assert shots.classify(site) == "interior"
    path = shots.auto_shot(site)
    assert path.name == "Walkthrough" and "free space" in path.description
    s = cp.sample_path(path)
    assert inside_l_room(s.locations[:, :2], 0.3).all()    # never through a wall or the pillar
    assert np.allclose(s.locations[:, 2], space.eye)
    ends = s.locations[[0, -1], :2]
    # the ends lie at the far ends of the L: one in the hall's west end, one in the wing's north
    west, north = ends[np.argmin(ends[:, 0])], ends[np.argmax(ends[:, 1])]
    assert west[0] < 3.0 and north[1] > 9.0
    report = shots.check_clearance(path, site)
    assert report.ok, report.message()
    assert report.distances.min() >= 0.4
    # the walk looks where it goes: the view turns with the route (into the wing)
    from addon.core.rotation import quaternions_to_matrices
    view = -quaternions_to_matrices(s.rotations)[:, :, 2]
    step = np.diff(s.locations, axis=0)
    moving = np.linalg.norm(step, axis=1) > 1e-6
    cos = (view[:-1][moving, :2] * step[moving, :2]).sum(1) / (
        np.linalg.norm(view[:-1][moving, :2], axis=1) * np.linalg.norm(step[moving, :2], axis=1))
    assert np.median(cos) > 0.8


def test_free_space_walk_through_the_demo_without_stations():
    """The demo theatre with its stations removed is still an interior; the walk through its
    free space keeps clear of the seats and walls and covers a good part of the hall."""
    from addon.core.demo import simulate_demo

    scan_set = simulate_demo(n_points=60_000).scan_set
    site = shots.site_from_scan_set(scan_set, hint=None)
    site.stations = {}
    assert shots.classify(site) == "interior"
    path = shots.auto_shot(site)
    assert path.name == "Walkthrough" and "free space" in path.description
    report = shots.check_clearance(path, site)
    assert report.ok, report.message()
    s = cp.sample_path(path)
    walked = np.linalg.norm(np.diff(s.locations, axis=0), axis=1).sum()
    assert walked > 0.5 * float(site.size[1])                # down the length of the hall
    assert ((s.locations >= site.lo) & (s.locations <= site.hi)).all()


def test_free_space_needs_room_to_walk():
    rng = np.random.default_rng(8)
    solid = rng.uniform(0, 4, (20000, 3))                   # a block of points: no free space
    with pytest.raises(ValueError, match="free space"):
        shots.plan_free_path(shots.make_site(solid))
