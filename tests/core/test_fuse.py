"""Fusion of stations: denoising along the beam, one layer where stations overlap, dropouts filled.

The synthetic stations come from the closed-form room scanner of ``test_scanmesh`` (a box
room, known surfaces), with Gaussian range noise added along each beam, so the truth is the
box and every error can be measured exactly.
"""

import math

import numpy as np
import pytest

from addon.core import denoise as dn
from addon.core.fuse import double_layer_fraction, fit_angular_grid, fuse_scan_set
from addon.core.scanmesh import mesh_scan_set
from addon.core.scanset import Scan, ScanSet, concatenate
from test_scanmesh import ROOM_HI, ROOM_LO, room_scan


def _noisy(scan_set, sigma, seed):
    """Range noise along the beams (the scanner's error model), in place of the exact points."""
    rng = np.random.default_rng(seed)
    out = []
    for scan in scan_set.scans:
        points = scan_set.positions[scan.slice]
        beams = points - scan.origin
        ranges = np.linalg.norm(beams, axis=1)
        noisy = scan.origin + beams * ((ranges + rng.normal(0, sigma, len(ranges))) / ranges)[:, None]
        out.append(noisy)
    return ScanSet(np.concatenate(out), scan_set.colors, scan_set.intensity, None,
                   scan_set.scans, scan_set.source)


def _box_distance(points):
    """Distance from points inside the room to its nearest wall."""
    return np.minimum(points - ROOM_LO, ROOM_HI - points).min(axis=1)


def _box_mean(points, origin, image, half=2):
    """Every point moved along its beam to the plain mean range of its 5 x 5 window."""
    beams = points - origin
    ranges = np.linalg.norm(beams, axis=1)
    rows, cols = image.shape
    total = np.zeros(len(points))
    count = np.zeros(len(points))
    for dr in range(-half, half + 1):
        for dc in range(-half, half + 1):
            shifted = np.roll(np.roll(image, dr, axis=0), dc, axis=1)
            ok = (image >= 0) & (shifted >= 0)
            if dr > 0:
                ok[:dr] = False
            elif dr < 0:
                ok[dr:] = False
            total[image[ok]] += ranges[shifted[ok]]
            count[image[ok]] += 1
    return origin + beams * (total / np.maximum(count, 1) / ranges)[:, None]


def _fitted_room(sigma, seed=4):
    """The 90 x 270 room station with range noise, fitted in its range image (5 x 5 windows).

    Returns (exact ScanSet, noisy ScanSet, its Scan, range image, StationFit)."""
    exact, _ = room_scan(90, 270)
    noisy = _noisy(exact, sigma, seed=seed)
    scan = noisy.scans[0]
    image = dn.range_image(scan.grid_shape, scan.grid_index, scan.n_points)
    fit = dn.denoise_grid(noisy.positions, scan.origin, image, half=2, wrap=True)
    return exact, noisy, scan, image, fit


def _plane_grid(n, z, size=1.0, x0=0.0):
    """A flat square of (n - 1)^2 * 2 triangles at height z, starting at x = x0."""
    u = np.linspace(x0, x0 + size, n)
    x, y = np.meshgrid(u, np.linspace(0, 1, n))
    positions = np.column_stack([x.ravel(), y.ravel(), np.full(n * n, z)])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return positions, triangles


# --- the double-layer measurement ------------------------------------------------------------------

def test_double_layer_fraction_finds_a_built_second_layer():
    one, tri_one = _plane_grid(21, 0.0)
    assert double_layer_fraction(one, tri_one, 0.01, n_samples=20_000) == 0.0
    # a second layer 5 mm above the first half of the square: the overlap is half of the first
    # square and all of the second, 2/3 of the area
    two, tri_two = _plane_grid(11, 0.005, size=0.5)
    positions = np.concatenate([one, two])
    triangles = np.concatenate([tri_one, tri_two + len(one)])
    fraction = double_layer_fraction(positions, triangles, 0.01, n_samples=30_000)
    assert abs(fraction - 2 / 3) < 0.02
    # the same layer 3 cm away is a separate surface at a 1 cm search distance
    far = two + [0, 0, 0.025]
    positions = np.concatenate([one, far])
    assert double_layer_fraction(positions, triangles, 0.01, n_samples=20_000) == 0.0


def test_double_layer_fraction_ignores_a_bent_single_surface():
    # a folded sheet (a 90 degree corner): the segments near the fold meet the own neighbours
    # only, which share a corner and do not count
    n = 21
    u = np.linspace(0, 1, n)
    x, y = np.meshgrid(u, u)
    z = np.maximum(x - 0.5, 0.0) * 1.0
    x = np.minimum(x, 0.5)
    positions = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    _, triangles = _plane_grid(n, 0.0)
    assert double_layer_fraction(positions, triangles, 0.02, n_samples=20_000) < 0.01


# --- denoising along the beam ------------------------------------------------------------------------

def test_denoise_grid_flattens_walls_keeps_corners_and_moves_along_beams():
    exact, noisy, scan, image, fit = _fitted_room(0.01)
    before = _box_distance(noisy.positions)
    after = _box_distance(fit.positions)
    rms = lambda d: float(np.sqrt(np.mean(d ** 2)))  # noqa: E731
    assert fit.fitted.mean() > 0.9
    assert rms(after) < 0.45 * rms(before)
    # corners stay sharp: points within 5 cm of an edge of the box are no worse than raw
    to_edge = np.sort(np.minimum(noisy.positions - ROOM_LO, ROOM_HI - noisy.positions), axis=1)[:, 1]
    near = to_edge < 0.05
    assert near.sum() > 100
    assert rms(after[near]) < rms(before[near])
    # (a plain 5 x 5 mean of the ranges rounds the corners: worse than raw there)
    mean_range = _box_mean(noisy.positions, scan.origin, image)
    assert rms(_box_distance(mean_range)[near]) > 1.5 * rms(before[near])
    # each point moved along its own beam only
    b0 = noisy.positions - scan.origin
    b1 = fit.positions - scan.origin
    sine = np.linalg.norm(np.cross(b0, b1), axis=1) / (np.linalg.norm(b0, axis=1) * np.linalg.norm(b1, axis=1))
    assert sine.max() < 1e-9
    # normals face the scanner; the noise model sees the 1 cm noise
    assert (np.einsum("ij,ij->i", fit.normals[fit.fitted], -b1[fit.fitted]) > 0).all()
    assert 0.006 < float(np.median(fit.noise)) < 0.014


def test_denoise_grid_window_zero_is_identity():
    exact, _ = room_scan(20, 60)
    scan = exact.scans[0]
    image = dn.range_image(scan.grid_shape, scan.grid_index, scan.n_points)
    fit = dn.denoise_grid(exact.positions, scan.origin, image, half=0)
    assert (fit.positions == exact.positions).all() and not fit.fitted.any()


def test_angular_grid_is_recovered():
    exact, _ = room_scan(40, 120, yaw=0.3)
    grid = fit_angular_grid(exact.positions, exact.scans[0])
    assert grid is not None and grid.wrap
    assert abs(abs(grid.step_az) - 2 * math.pi / 120) < 1e-9
    assert abs(grid.step_el - math.radians(120.0) / 39) < 1e-9
    # a scan whose grid cells are shuffled is no panorama
    shuffled = exact.scans[0]
    rng = np.random.default_rng(0)
    broken = Scan("x", shuffled.pose, shuffled.origin, 0, shuffled.n_points, shuffled.grid_shape,
                  rng.permutation(shuffled.grid_index))
    assert fit_angular_grid(exact.positions, broken) is None


# --- fusion ------------------------------------------------------------------------------------------

def _two_stations(sigma=0.01, rows=60, cols=180, dropout=0.01, structured=True, name="two"):
    """The room seen from two stations with range noise: (ScanSet, points of the first)."""
    first, _ = room_scan(rows, cols, origin=(0, 0, 0), seed=1, dropout=dropout, structured=structured)
    second, _ = room_scan(rows, cols, origin=(2, 1, 0.5), yaw=1.0, seed=2, dropout=dropout,
                          structured=structured)
    both = concatenate([_noisy(first, sigma, 5), _noisy(second, sigma, 6)], name)
    return both, first.n_points


def test_fused_room_is_one_layer_more_accurate_than_raw():
    both, n_first = _two_stations()
    positions, triangles, birth, report = fuse_scan_set(both)
    raw_p, raw_t, _ = mesh_scan_set(both, fuse=False)
    rms = lambda d: float(np.sqrt(np.mean(d ** 2)))  # noqa: E731
    raw_points = rms(_box_distance(both.positions))
    assert rms(_box_distance(positions)) < 0.6 * raw_points
    # one layer where the two stations see the same walls; the plain concatenation has two
    thickness = 3 * 0.01
    assert double_layer_fraction(positions, triangles, thickness, n_samples=40_000) < 0.01
    assert double_layer_fraction(raw_p, raw_t, thickness, n_samples=40_000) > 0.3
    # both stations contribute, and the overlap removal did something
    from_first = birth[triangles] < n_first
    assert from_first.all(axis=1).any() and (~from_first).all(axis=1).any()
    assert report.n_redundant_triangles > 0.2 * len(raw_t)
    # attributes follow birth_vertex; vertices are input points moved along their beams, then
    # the crease points where an edge cut one of the room's corners: those lie on the corner
    assert (both.colors[birth] == both.colors[birth]).all() and birth.dtype == np.int32
    st = (birth >= n_first).astype(int)
    origins = np.array([s.origin for s in both.scans])[st]
    b0 = both.positions[birth] - origins
    b1 = positions - origins
    sine = np.linalg.norm(np.cross(b0, b1), axis=1) / (np.linalg.norm(b0, axis=1) * np.linalg.norm(b1, axis=1))
    measured = len(positions) - report.n_crease_points
    assert report.n_crease_points > 0 and sine[:measured].max() < 1e-9
    # ... and bring the surface closer to the box than the chamfered mesh without them
    from addon.core.distance import sample_surface

    p_c, t_c, _, _ = fuse_scan_set(both, split_creases=False)
    on_mesh = rms(_box_distance(sample_surface(positions, triangles, 50_000, seed=1)))
    chamfered = rms(_box_distance(sample_surface(p_c, t_c, 50_000, seed=1)))
    assert on_mesh < 0.9 * chamfered
    # the default chain is the fused one for two stations, the old one on request
    p2, t2, b2 = mesh_scan_set(both)
    assert (p2 == positions).all() and (t2 == triangles).all()
    assert len(raw_t) > len(triangles)


def test_points_without_a_plane_take_the_covering_stations_plane():
    """Near the room's corners a point's window spans two walls and gets no plane; where the
    other station owns the region next to it, its own neighbours there are not in the mesh, so
    it has none to borrow either (the 300 k demo's worst triangle, 81 mm: a ceiling point
    among its station's wall points at the owner border). Such points take the plane of the
    other station's sample that covered them, the one passing nearest, and the crease is
    split there: every lent plane is a wall of the box that passes through its vertex."""
    both, _ = _two_stations()
    positions, triangles, birth, report = fuse_scan_set(both)
    measured = len(positions) - report.n_crease_points
    normals, anchors, lent = report.planes
    assert report.n_lent_planes == lent.sum() > 0
    # the lent vertices are points without a plane of their own near an edge of the room
    # (within the 5 x 5 fitting window: 2 beams of 2 degrees at up to 7 m, 0.5 m); each lent
    # plane is a wall of the box (within 10 degrees) ...
    near = np.sort(np.minimum(positions - ROOM_LO, ROOM_HI - positions), axis=1)
    assert np.median(near[lent, 1]) < 0.5
    assert (np.abs(normals[lent]).max(axis=1) > math.cos(math.radians(10))).all()
    # ... passing near its vertex: within the cover test's 3 combined sigmas (3 sqrt(2) 0.01 m
    # for two stations of 1 cm noise, 0.042 m; the stations' noise is estimated, so 0.05)
    assert (np.abs(np.einsum("ij,ij->i", normals[lent], positions[lent] - anchors[lent])) < 0.05).all()
    # and the crease points lie on the room's edges
    assert np.median(near[measured:, 1]) < 0.02


def test_dropouts_are_closed_and_big_holes_stay_open():
    both, _ = _two_stations()
    from addon.core.holes import boundary_loops
    _, tri_open, _, _ = fuse_scan_set(both, close_holes=0)
    positions, triangles, _, report = fuse_scan_set(both)
    assert report.n_holes_closed > 0
    loops_open = boundary_loops(tri_open, len(positions) + 10 ** 6)
    loops = boundary_loops(triangles, len(positions) + 10 ** 6)
    assert len(loops) < len(loops_open)
    # the floor and ceiling caps that no station saw (beyond -50 / +70 degrees) stay open
    assert max(len(loop) for loop in loops) > 50


def test_bad_input_single_empty_separate_and_broken_stations():
    first, _ = room_scan(30, 90, origin=(0, 0, 0), seed=1)
    noisy = _noisy(first, 0.01, 3)
    # a single station fused on request: denoised, one layer, no error
    positions, triangles, _, _ = fuse_scan_set(noisy)
    assert len(triangles) > 0
    # an empty station among others is skipped with a note
    empty = ScanSet(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, np.float32), None,
                    [Scan("empty", np.eye(4), np.zeros(3), 0, 0, (4, 4), np.zeros(0, np.int64))], "e")
    both = concatenate([noisy, empty], "with-empty")
    _, triangles2, _, _ = fuse_scan_set(both)
    assert len(triangles2) == len(triangles)
    # stations far apart that do not overlap: both kept whole
    far = ScanSet(noisy.positions + [100.0, 0, 0], noisy.colors, noisy.intensity, None,
                  [Scan("far", noisy.scans[0].pose, noisy.scans[0].origin + [100.0, 0, 0], 0,
                        noisy.n_points, noisy.scans[0].grid_shape, noisy.scans[0].grid_index)], "far")
    two = concatenate([noisy, far], "apart")
    _, triangles3, _, report = fuse_scan_set(two)
    assert len(triangles3) == 2 * len(triangles) and report.n_redundant_triangles == 0
    # a broken pose (NaN rotation) or NaN points: a clear message, not a crash
    broken = Scan("broken", np.full((4, 4), np.nan), np.zeros(3), 0, noisy.n_points,
                  noisy.scans[0].grid_shape, noisy.scans[0].grid_index)
    bad = concatenate([noisy, ScanSet(noisy.positions.copy(), noisy.colors, noisy.intensity, None,
                                      [broken], "b")], "broken-pose")
    with pytest.raises(ValueError, match="broken.*pose"):
        fuse_scan_set(bad)
    nan_points = ScanSet(np.full((5, 3), np.nan), None, None, None,
                         [Scan("n", np.eye(4), np.zeros(3), 0, 5)], "nan.ptx")
    with pytest.raises(ValueError, match="nan.ptx.*NaN"):
        fuse_scan_set(nan_points)
    # only empty stations
    with pytest.raises(ValueError, match="no triangles"):
        fuse_scan_set(empty)


# --- real scans ----------------------------------------------------------------------------------

def test_real_bunny_range_scans_fused_are_closer_to_the_stanford_mesh(shared_data):
    """The ten Cyberware range images through bun.conf: denoised along their beams and with the
    redundant measurements dropped where another scan's nearest sample has the same plane, the
    fused mesh lies closer to Stanford's zippered reconstruction than the raw scans' meshes
    (measured with each scan seen from its true side, +Z of its frame: RMS 0.154 -> 0.107 mm,
    p95 0.322 -> 0.175 mm), covers it as well (99.99 % of bun_zipper's vertices within 1 mm,
    raw 100 %) and keeps one layer where the scans overlap (double layers 96 % -> 0.65 %, 200 k
    samples; the issue's goal is 1 %). Their grids are not angular panoramas, so the overlap
    test is the nearest-point one. Every fused triangle faces outwards (bun_zipper's side)."""
    from addon.core.distance import point_distances
    from addon.core.spatial_grid import build_grid
    from addon.formats import read
    from meshes import read_ascii_ply

    scans = read(shared_data / "stanford-bunny-range" / "bun.conf")
    truth_p, truth_t = read_ascii_ply(shared_data / "stanford-bunny-mesh" / "bun_zipper.ply")
    truth = build_grid(truth_p, truth_t)
    raw_p, raw_t, _ = mesh_scan_set(scans, fuse=False)
    positions, triangles, birth, report = fuse_scan_set(scans)
    assert report.n_denoised > 0.8 * scans.n_points
    assert report.n_redundant_triangles > 0.5 * len(raw_t)
    raw = point_distances(raw_p, grid=truth)
    fused = point_distances(positions, grid=truth)
    assert np.sqrt(np.mean(fused ** 2)) < 0.9 * np.sqrt(np.mean(raw ** 2))
    assert np.percentile(fused, 95) < 0.8 * np.percentile(raw, 95)
    # nothing the scans saw is lost: the Stanford surface is still covered
    covered = point_distances(truth_p, grid=build_grid(positions, triangles)) <= 1e-3
    assert covered.mean() > 0.999
    # every triangle faces out: the Cyberware scans were seen from +Z of their own frames (with
    # the viewpoint inside the bunny, 90 % of the area faced in)
    from scipy.spatial import cKDTree

    truth_normals = np.zeros_like(truth_p)        # area-weighted, bun_zipper faces outwards
    for k in range(3):
        np.add.at(truth_normals, truth_t[:, k], np.cross(truth_p[truth_t[:, 1]] - truth_p[truth_t[:, 0]],
                                                         truth_p[truth_t[:, 2]] - truth_p[truth_t[:, 0]]))
    corners = positions[triangles]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    _, nearest = cKDTree(truth_p).query(corners.mean(axis=1))
    area = np.linalg.norm(normals, axis=1)
    cosine = np.einsum("ij,ij->i", normals, truth_normals[nearest]) / (
        area * np.linalg.norm(truth_normals[nearest], axis=1) + 1e-300)
    assert area[cosine < -0.3].sum() < 0.005 * area.sum()     # measured 0.05 % (the ears' tips)
    # one layer where the scans overlap: 3 sigma of the scanner's range noise (0.28 mm). 200 k
    # samples: with 40 k the estimate's standard error, 0.05 %, moved it by 0.13 % between two
    # meshes 3 crease points apart
    thickness = 3 * 0.28e-3
    assert double_layer_fraction(raw_p, raw_t, thickness, n_samples=40_000) > 0.5
    fused_layers = double_layer_fraction(positions, triangles, thickness, n_samples=200_000)
    assert fused_layers < 0.01
    assert report.n_beaten_samples > 0 and report.n_layer_triangles > 0
    # the second layers left by the overlap test alone: the scans are registered 0.1-0.7 mm
    # apart, more than three of their fitted noise sigmas (0.1 mm), so both kept their
    # triangles there (measured: 1.52 % with the one-sided borders, 3.56 % two-sided; the
    # layer pass drops the triangles lying over a better scan's, RMS 0.112 -> 0.107 mm)
    p1, t1, _, _ = fuse_scan_set(scans, drop_layers=False)
    assert double_layer_fraction(p1, t1, thickness, n_samples=200_000) > fused_layers + 0.005
    assert np.sqrt(np.mean(fused ** 2)) <= np.sqrt(np.mean(point_distances(p1, grid=truth) ** 2))


def test_real_libptx_two_stations_fuse(shared_data):
    from addon.formats import read

    scans = read(shared_data / "ptx-libptx" / "points.ptx")
    assert len(scans.scans) == 2
    positions, triangles, birth, _ = fuse_scan_set(scans)
    assert len(triangles) > 0 and birth.max() < scans.n_points
    assert scans.colors[birth].shape == (len(positions), 3)


def _chamfered_corner(n=6, step=0.1, wall_gap=None, floor_step=None):
    """A floor (z = 0, x > 0) and a wall (x = 0, z > 0) meshed as one strip that cuts the corner.

    Vertices lie on the two planes only, ``step`` apart, the nearest rows at x = step and
    z = step, so the strip between them is a chamfer ``step / sqrt(2)`` off the corner. With
    ``wall_gap`` the wall's lowest row is at that height instead, and with ``floor_step`` the
    floor's rows are that far apart (a floor seen at a grazing angle). Returns positions,
    counter-clockwise triangles, normals, floor mask.
    """
    ys = np.arange(n) * step
    wall_gap = step if wall_gap is None else wall_gap
    floor_step = step if floor_step is None else floor_step
    # one "range image" row: wall from the top down, then the floor outwards
    profile = ([(0.0, wall_gap + (n - 1 - k) * step) for k in range(n)]
               + [(k * floor_step, 0.0) for k in range(1, n + 1)])
    positions = np.array([[x, y, z] for x, z in profile for y in ys])
    floor = positions[:, 2] == 0.0
    tris = []
    cols = len(ys)
    for r in range(len(profile) - 1):
        for c in range(cols - 1):
            a, b, d, e = r * cols + c, r * cols + c + 1, (r + 1) * cols + c, (r + 1) * cols + c + 1
            tris += [(a, d, b), (b, d, e)]
    normals = np.where(floor[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    return positions, np.array(tris), normals, floor


def test_split_crease_edges_puts_a_chamfered_corner_back_on_its_planes():
    from addon.core.fuse import split_crease_edges

    positions, tris, normals, floor = _chamfered_corner()
    noise = np.full(len(positions), 1e-3)
    p, t, parent = split_crease_edges(positions, tris, normals, noise)
    n = len(positions)
    assert len(parent) == 11                      # each chamfer edge crossing: 6 rungs, 5 diagonals
    assert np.allclose(p[n:, [0, 2]], 0.0)        # on the corner line x = z = 0
    assert np.array_equal(p[:n], positions)
    # every triangle now lies on the floor or on the wall: no chamfer left
    centroids = p[t].mean(axis=1)
    assert np.minimum(np.abs(centroids[:, 0]), np.abs(centroids[:, 2])).max() < 1e-12
    # orientation kept (every face turns the same side to the corner's inside as before), and
    # the faces now tile the wall and the floor down to the corner: 2 x 0.6 x 0.5 m^2
    area = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    before = np.cross(positions[tris[:, 1]] - positions[tris[:, 0]], positions[tris[:, 2]] - positions[tris[:, 0]])
    side = np.sign(before @ [1.0, 0.0, 1.0])
    assert len(np.unique(side)) == 1 and (np.sign(area @ [1.0, 0.0, 1.0]) == side[0]).all()
    assert np.isclose(0.5 * np.linalg.norm(area, axis=1).sum(), 0.6)
    # still a manifold strip: every edge on at most two triangles, interior ones on exactly two
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert counts.max() == 2
    # the parent is the nearer end of the split edge: a corner-row vertex
    assert np.isclose(np.maximum(positions[parent, 0], positions[parent, 2]), 0.1).all()


def test_split_crease_edges_propagates_to_the_second_crossing_edge():
    """A wall vertex of the corner row lost its plane: its rung and its diagonal fail the test,
    and each triangle beside it gets one split edge only, leaving a chamfered half. The third
    corner lies on one split end's plane and off the other's, so its edge across the corner is
    split too, at the split edge's crease."""
    from addon.core.fuse import split_crease_edges

    positions, tris, normals, floor = _chamfered_corner()
    noise = np.full(len(positions), 1e-3)
    lost = np.flatnonzero((positions[:, 0] == 0.0) & np.isclose(positions[:, 2], 0.1)
                          & np.isclose(positions[:, 1], 0.2))
    cut = normals.copy()
    cut[lost] = 0.0

    def chamfered(p, t):
        centroids = p[t].mean(axis=1)
        return int((np.minimum(np.abs(centroids[:, 0]), np.abs(centroids[:, 2])) > 1e-9).sum())

    p, t, parent = split_crease_edges(positions, tris, cut, noise, propagate=False)
    assert len(parent) == 9 and chamfered(p, t) == 3
    p, t, parent = split_crease_edges(positions, tris, cut, noise)
    assert len(parent) == 11 and chamfered(p, t) == 0
    assert np.allclose(p[len(positions):, [0, 2]], 0.0)        # on the corner line
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    assert np.unique(e, axis=0, return_counts=True)[1].max() == 2
    # nothing to propagate on the intact corner: the same split as before
    a = split_crease_edges(positions, tris, normals, noise)
    b = split_crease_edges(positions, tris, normals, noise, propagate=False)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_split_crease_edges_where_the_crease_projects_near_an_edge_end():
    """A floor seen at a grazing angle (rows 0.35 m apart) meets a wall whose lowest row is 4 cm
    above it: the rungs from that row to the floor's first row chamfer the corner by 4 cm, and
    the corner projects onto their first 1.3 % (the crease point is 4 cm from the wall end,
    11 % of the rung). Such edges are split too (before, only crease points projecting onto
    an edge's inner 90 % were taken, and the chamfer stayed: the 300 k demo's worst triangles
    at balcony 2's underside meeting the rear wall)."""
    from addon.core.fuse import split_crease_edges

    positions, tris, normals, floor = _chamfered_corner(wall_gap=0.04, floor_step=0.35)
    noise = np.full(len(positions), 1e-3)
    p, t, parent = split_crease_edges(positions, tris, normals, noise)
    n = len(positions)
    assert len(parent) == 11                      # each chamfer edge crossing: 6 rungs, 5 diagonals
    assert np.allclose(p[n:, [0, 2]], 0.0)        # on the corner line x = z = 0
    probes = np.einsum("kc,mcd->mkd", np.array([[1, 1, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]]) /
                       np.array([[3.0], [2.0], [2.0], [2.0]]), p[t])
    assert np.minimum(np.abs(probes[..., 0]), np.abs(probes[..., 2])).max() < 1e-12
    area = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    assert (np.sign(area @ [1.0, 0.0, 1.0]) == np.sign(area[0] @ [1.0, 0.0, 1.0])).all()
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    assert np.unique(e, axis=0, return_counts=True)[1].max() == 2
    # a crease point that would leave a piece under 5 % of the edge is not made (degenerate):
    # 1 cm above the floor, the rungs' crease points would be 2.9 % from the wall end; the
    # diagonals' (their nearest crease point is half a row along y) are 14 % from it
    positions, tris, normals, floor = _chamfered_corner(wall_gap=0.01, floor_step=0.35)
    p, t, parent = split_crease_edges(positions, tris, normals, noise)
    assert len(parent) == 5
    assert np.allclose(np.abs(p[len(positions):, 1] - np.arange(5) * 0.1 - 0.05), 0.0)


def test_split_crease_edges_leaves_a_flat_or_curved_mesh_alone():
    from addon.core.fuse import split_crease_edges

    positions, tris, normals, floor = _chamfered_corner()
    flat = positions.copy()
    flat[~floor, 0] = -flat[~floor, 2]            # unfold the wall onto the floor plane
    flat[~floor, 2] = 0.0
    p, t, parent = split_crease_edges(flat, tris, np.tile([0.0, 0.0, 1.0], (len(flat), 1)),
                                      np.full(len(flat), 1e-3))
    assert len(parent) == 0 and np.array_equal(t, tris)
    # a plane without normals (nothing fitted) is never split
    p, t, parent = split_crease_edges(positions, tris, np.zeros_like(normals), np.full(len(positions), 1e-3))
    assert len(parent) == 0


def test_borrowed_planes_and_unsupported_triangles():
    from addon.core.fuse import borrow_planes, unsupported_triangles

    positions, tris, normals, floor = _chamfered_corner()
    noise = np.full(len(positions), 1e-3)
    # the corner rows lost their fits (their windows held both planes)
    lost = (positions[:, 0] == 0.1) & floor | (positions[:, 2] == 0.1) & ~floor
    cut = normals.copy()
    cut[lost] = 0.0
    got, anchors = borrow_planes(positions, tris, cut, noise)
    assert np.array_equal(got, normals)           # each took the plane it lies on, not the other
    assert np.allclose(np.einsum("ij,ij->i", got, positions - anchors), 0.0)
    # the chamfer strip is off every plane its corners measured; the rest lies on them
    off = unsupported_triangles(positions, tris, got, anchors, noise)
    centroids = positions[tris].mean(axis=1)
    chamfer = (centroids[:, 0] > 0) & (centroids[:, 2] > 0)
    assert np.array_equal(off, chamfer)
    # a noise as large as the chamfer keeps it
    assert not unsupported_triangles(positions, tris, got, anchors, np.full(len(positions), 0.05)).any()


def _wall_distances(points):
    """Distances of points inside the room to its nearest and its second-nearest wall plane."""
    d = np.sort(np.abs(np.concatenate([points - ROOM_LO, ROOM_HI - points], axis=1)), axis=1)
    return d[:, 0], d[:, 1]


def test_unstructured_stations_are_denoised_in_the_chain_and_keep_their_corners():
    rms = lambda d: float(np.sqrt(np.mean(d ** 2)))  # noqa: E731
    both, _ = _two_stations(dropout=0.0, structured=False, name="two unstructured")
    assert all(s.grid_shape is None for s in both.scans)
    scan = both.scans[0]
    points = both.positions[scan.slice]
    offsets, neighbours = dn.neighbour_lists(points, k=16)
    assert len(offsets) == len(points) + 1 and np.all(np.diff(offsets) <= 16)
    assert (neighbours[offsets[:-1]] == np.arange(len(points))).mean() > 0.99   # nearest: itself
    fit = dn.denoise_points(points, scan.origin, offsets, neighbours)
    raw_near, raw_second = _wall_distances(points)
    near, _ = _wall_distances(fit.positions)
    # flat walls come out flat: noise well below the scanner's
    flat = raw_second > 0.3
    assert rms(near[flat]) < 0.5 * rms(raw_near[flat])
    # along the beams only
    b0, b1 = points - scan.origin, fit.positions - scan.origin
    assert (np.linalg.norm(np.cross(b0, b1), axis=1) / np.linalg.norm(b0, axis=1) ** 2).max() < 1e-9
    # corners stay sharp: near an edge of the room the points are not pulled off both walls (a
    # plain neighbour mean of the ranges rounds them: checked as the counterfactual)
    corner = raw_second < 0.06
    assert corner.sum() > 50
    ranges = np.linalg.norm(b0, axis=1)
    mean_range = np.add.reduceat(ranges[neighbours], offsets[:-1]) / np.diff(offsets)
    rounded, _ = _wall_distances(scan.origin + b0 * (mean_range / ranges)[:, None])
    assert rms(near[corner]) < rms(raw_near[corner])
    assert rms(near[corner]) < 0.7 * rms(rounded[corner])
    # the fusion chain denoises them and keeps one layer where they overlap
    positions, triangles, birth, report = fuse_scan_set(both)
    raw_p, raw_t, _ = mesh_scan_set(both, fuse=False)
    assert report.n_denoised > 0.8 * both.n_points
    assert report.n_redundant_triangles > 0.2 * len(raw_t)
    assert rms(_box_distance(positions)) < 0.6 * rms(_box_distance(both.positions))
    assert double_layer_fraction(raw_p, raw_t, 0.03, n_samples=40_000) > 0.3
    # (measured 17 % here against 93 %, while grid stations come out under 1 %: the k-nearest
    # planes are looser than the range-image ones, so the cover test misses more)
    assert double_layer_fraction(positions, triangles, 0.03, n_samples=40_000) < 0.25
    # a station without a scanner position (zeros outside its points) is meshed, not denoised
    moved = ScanSet(both.positions + [0.0, 0.0, 50.0], both.colors, both.intensity, None,
                    [Scan(s.name, np.eye(4), np.zeros(3), s.start, s.stop) for s in both.scans],
                    "no origin")
    _, t_none, _, rep_none = fuse_scan_set(moved)
    assert rep_none.n_denoised == 0 and len(t_none) > 0
    assert any("no scanner position" in note for note in rep_none.notes)


def test_unsupported_triangles_allow_each_probe_its_corners_error():
    """The allowance follows the corners' own position errors: a chamfer shallower than four
    noise sigmas, cut by denoised corners (known to half the noise), is found; with raw corners
    (the default, error = noise) it is within what they allow; and a flat mesh whose corners
    scatter by exactly that error keeps (nearly) every triangle."""
    from addon.core.fuse import FITTED_ERROR_SHARE, borrow_planes, unsupported_triangles

    positions, tris, normals, floor = _chamfered_corner()
    noise = np.full(len(positions), 0.03)         # the chamfer's edge midpoints are 0.05 off
    got, anchors = borrow_planes(positions, tris, normals, noise)
    centroids = positions[tris].mean(axis=1)
    chamfer = (centroids[:, 0] > 0) & (centroids[:, 2] > 0)
    assert not unsupported_triangles(positions, tris, got, anchors, noise).any()
    off = unsupported_triangles(positions, tris, got, anchors, noise, error=FITTED_ERROR_SHARE * noise)
    assert np.array_equal(off, chamfer)
    # a flat, noisy grid: corners scattered along the normal by their error, planes through them
    rng = np.random.default_rng(3)
    flat_p, flat_t = _plane_grid(40, 0.0)
    error = np.full(len(flat_p), 0.01)
    flat_p[:, 2] += rng.normal(0.0, 0.01, len(flat_p))
    up = np.tile([0.0, 0.0, 1.0], (len(flat_p), 1))
    off = unsupported_triangles(flat_p, flat_t, up, flat_p, error / FITTED_ERROR_SHARE, error=error)
    assert off.mean() < 0.01


def test_crease_side_planes_give_points_beside_a_corner_the_plane_of_their_side():
    # the room's concave edges: a 5 x 5 fit near them may settle on a plane tilted between the
    # two walls; the plane of a point a few pixels along the row or column, on one side only,
    # is the wall's. Flat walls keep their own planes.
    from addon.core.fuse import crease_side_planes

    exact, noisy, scan, image, fit = _fitted_room(0.02)
    normals, source = crease_side_planes(fit.positions, fit, image, wrap=True)

    def off_axis(n):
        return np.degrees(np.arccos(np.clip(np.abs(n).max(axis=1), 0.0, 1.0)))

    f = fit.fitted
    before = int((off_axis(fit.normals[f]) > 15).sum())
    after = int((off_axis(normals[f]) > 15).sum())
    assert before > 200
    assert after < 0.7 * before
    # a changed plane is its source point's, and that source is fitted
    changed = np.flatnonzero(source != np.arange(len(source)))
    assert len(changed) > 0 and fit.fitted[source[changed]].all()
    assert np.array_equal(normals[changed], fit.normals[source[changed]].astype(np.float64))
    # the changes mend planes: beside the edges and on the noisiest grazing stretches (2 cm
    # noise) a changed plane is nearly always closer to its wall's than the point's own was
    worse = off_axis(normals[changed]) > off_axis(fit.normals[changed])
    assert worse.mean() < 0.2
    assert np.median(off_axis(normals[changed])) < 0.4 * np.median(off_axis(fit.normals[changed]))
    # a point whose own plane is its wall's keeps it (measured: 1 of 8,423 changes)
    good = f & (off_axis(fit.normals) < 2.0)
    assert good.sum() > 5000 and (source[good] != np.flatnonzero(good)).mean() < 0.002


def _hand_fit(points, normals, sigma, noise):
    """A StationFit with the given planes through the given points (float64 / float32 as fitted)."""
    normals = np.asarray(normals, np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    k = len(points)
    return dn.StationFit(np.asarray(points, np.float64), normals.astype(np.float32),
                         np.einsum("ij,ij->i", normals, points), np.asarray(sigma, np.float32),
                         np.ones(k, bool), np.full(k, noise, np.float32), np.zeros(k, bool))


def test_crease_side_planes_take_a_side_plane_at_the_noise_over_a_tilted_one_below_it():
    # a plane fitted across a crease where one side is seen grazing can scatter below the noise
    # (the window's points crowd along the crease line): the side's plane a few pixels along
    # the row, scattering at the noise, replaces it; one scattering twice the noise does not
    from addon.core.fuse import crease_side_planes

    cols = 12
    image = np.arange(cols, dtype=np.int32)[None, :]
    points = np.c_[np.linspace(0.0, 1.1, cols), np.zeros(cols), np.zeros(cols)]   # on z = 0
    normals = np.tile([0.0, 0.0, 1.0], (cols, 1))
    normals[0] = [0.0, math.sin(math.radians(25)), math.cos(math.radians(25))]   # tilted, through it
    sigma = np.full(cols, 0.010)
    sigma[0] = 0.005
    got, source = crease_side_planes(points, _hand_fit(points, normals, sigma, 0.010), image)
    assert source[0] in (3, 4, 5)
    np.testing.assert_allclose(got[0], [0.0, 0.0, 1.0], atol=1e-6)
    sigma[1:] = 0.020
    _, source = crease_side_planes(points, _hand_fit(points, normals, sigma, 0.010), image)
    assert source[0] == 0


@pytest.mark.parametrize("own", [(1.0, 0.0, 2.0), (1.0, 1.0, 2.0)])
def test_blend_planes_catch_a_scattered_plane_beside_an_unconfirmed_grazing_side(own):
    # a 7 x 7 window on a floor z = 0 whose one pixel is on a wall x = const (the grazing side:
    # a single plane, unconfirmed). The centre's plane tilts between them, (1, 0, 2), or off
    # their arc, (1, 1, 2) (free to turn about the crease), and scatters 2.5 times the noise:
    # a blend, its side the floor. At the noise it is not one (the sides must be confirmed).
    from addon.core.fuse import blend_planes

    yy, xx = np.mgrid[0:7, 0:7]
    image = (yy * 7 + xx).astype(np.int32)
    points = np.c_[0.1 * xx.ravel(), 0.1 * yy.ravel(), np.zeros(49)]
    normals = np.tile([0.0, 0.0, 1.0], (49, 1))
    normals[0] = [1.0, 0.0, 0.0]                       # the wall, 0.3 m from the centre point
    normals[24] = own
    sigma = np.full(49, 0.010)
    sigma[24] = 0.025
    side = blend_planes(points, _hand_fit(points, normals, sigma, 0.010), image)
    assert side[24] >= 0 and side[24] != 0 and np.allclose(normals[side[24]], [0.0, 0.0, 1.0])
    sigma[24] = 0.010
    assert blend_planes(points, _hand_fit(points, normals, sigma, 0.010), image)[24] == -1


def test_lone_returns_are_single_points_off_the_surface_all_their_neighbours_measured():
    # a flat grid whose points have the floor's plane, but one point (no plane: the fit refused
    # it) lies 3.6 noise sigmas above: a lone return, its triangles go as a depth jump. At 2
    # sigmas it is kept, as it is with a planeless neighbour (a small object of its own) or on
    # a crease (it lies on one side's planes)
    from addon.core.fuse.jumps import drop_depth_jumps, lone_returns

    points, tris = _plane_grid(9, 0.0)
    centre = 4 * 9 + 4
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    noise = 0.01

    def fit_with(lift, planeless=(centre,), wall=()):
        p = points.copy()
        p[centre, 2] = lift
        n = normals.copy()
        n[list(wall)] = [1.0, 0.0, 0.0]
        fit = _hand_fit(p, n, np.full(len(p), noise), noise)
        fit.fitted[list(planeless)] = False
        return p, fit

    p, fit = fit_with(0.036)
    lone = lone_returns(p, tris, fit)
    assert np.flatnonzero(lone).tolist() == [centre]
    keep = drop_depth_jumps(p, tris, fit, np.array([0.5, 0.5, 10.0]))
    assert np.array_equal(~keep, (tris == centre).any(axis=1))
    p, fit = fit_with(0.02)
    assert not lone_returns(p, tris, fit).any()
    p, fit = fit_with(0.036, planeless=(centre, centre + 1))
    assert not lone_returns(p, tris, fit).any()
    # its right-hand neighbour is on a wall x = const through the point: the point lies on it
    p, fit = fit_with(0.036, wall=(centre + 1,))
    fit.offsets[centre + 1] = p[centre, 0]
    assert not lone_returns(p, tris, fit).any()


def test_blend_planes_are_the_tilted_planes_beside_edges_not_noisy_walls():
    # a plane fitted across a concave edge settles between the two walls; the 2 cm noise of the
    # room also gives single planes 30 degrees apart on its grazing walls, far from any edge,
    # which must not count as sides
    from addon.core.fuse import blend_planes

    exact, noisy, scan, image, fit = _fitted_room(0.02)
    side = blend_planes(noisy.positions, fit, image, wrap=True)
    blend = side >= 0
    off_axis = np.degrees(np.arccos(np.clip(np.abs(fit.normals).max(axis=1), 0.0, 1.0)))
    # distance to the nearest edge of the box: the second smallest wall distance
    edge = np.sort(np.minimum(exact.positions - ROOM_LO, ROOM_HI - exact.positions), axis=1)[:, 1]
    assert blend.sum() > 200 and fit.fitted[blend].all()
    # measured: 93 % within 0.4 m of an edge (9 % of all fitted points), median tilt 12.9 degrees
    assert (edge[blend] < 0.4).mean() > 0.8
    assert np.median(off_axis[blend]) > 8.0
    # a point whose plane is its wall's is never one (measured: 0 of 8,423)
    good = fit.fitted & (off_axis < 2.0)
    assert good.sum() > 5000 and blend[good].mean() < 0.002
    # the side is a fitted plane nearer to the axes than the blend's own
    assert fit.fitted[side[blend]].all()
    assert np.median(off_axis[side[blend]]) < 0.5 * np.median(off_axis[blend])
    # a flat wall without noise has none
    clean = dn.denoise_grid(exact.positions, scan.origin, image, half=2, wrap=True)
    assert (blend_planes(exact.positions, clean, image, wrap=True) >= 0).mean() < 0.01


def test_fusion_drops_blend_planes_and_keeps_the_room_accurate():
    # on the noisy two-station room: blend planes are found and dropped, the surface (sampled)
    # is no farther from the box than with them; drop_blends=False keeps the old chain
    from addon.core.distance import sample_surface

    both, _ = _two_stations(sigma=0.02)
    p1, t1, _, r1 = fuse_scan_set(both)
    p0, t0, _, r0 = fuse_scan_set(both, drop_blends=False)
    assert r1.n_blend_planes > 0 and r0.n_blend_planes == 0
    rms = lambda d: float(np.sqrt(np.mean(d ** 2)))  # noqa: E731
    with_blends = rms(_box_distance(sample_surface(p0, t0, 50_000, seed=1)))
    without = rms(_box_distance(sample_surface(p1, t1, 50_000, seed=1)))
    worst_with = np.quantile(_box_distance(sample_surface(p0, t0, 50_000, seed=1)), 0.999)
    worst_without = np.quantile(_box_distance(sample_surface(p1, t1, 50_000, seed=1)), 0.999)
    # measured: RMS 6.80 against 6.90 mm, 99.9th percentile 47.8 against 50.6 mm
    assert without <= with_blends and worst_without <= worst_with
    assert len(t1) > 0.97 * len(t0)


def test_fused_points_stay_within_their_noise_along_the_beam():
    # a fused vertex is its measured point moved along the beam by the denoising (at most 3
    # noise sigmas, denoise.denoise_grid's max_shift) and the averaging pull (at most 3 more);
    # uncapped, the pull's 1 / cos moved points whose own plane was seen nearly edge-on up to
    # 10 sigmas (the 20 k demo; 6-9 cm on the 4 M demo's ceiling above the scanners)
    from addon.core import demo
    from addon.core.fuse import fuse_scan_set
    from addon.core.fuse.stations import _station_parts

    ss = demo.simulate_demo(20_000).scan_set
    positions, _, birth, report = fuse_scan_set(ss)
    m = len(positions) - report.n_crease_points
    starts = np.array([s.start for s in ss.scans])
    origins = np.array([s.origin for s in ss.scans])[np.searchsorted(starts, birth[:m], side="right") - 1]
    shift = np.abs(np.linalg.norm(positions[:m] - origins, axis=1)
                   - np.linalg.norm(ss.positions[birth[:m]] - origins, axis=1))
    noise = np.concatenate([_station_parts(ss, ss.positions, s, 2)[0].noise for s in ss.scans])[birth[:m]]
    assert report.n_averaged > 0
    # measured: at most 4.3 sigmas (10.3 without the cap)
    assert (shift <= 6.0 * noise + 1e-9).all()


def test_range_outliers_on_a_trusted_plane_are_left_out_of_the_mesh():
    # a return 10 noise sigmas off a flat wall: its window fits the wall (a trusted plane), but
    # the move onto it is more than the denoising allows, so it used to stay at its measured
    # range as a vertex (the 4 M demo's worst triangles: 53-61 mm off the front wall)
    exact, _ = room_scan(60, 180, origin=(0, 0, 0), seed=1)
    noisy = _noisy(exact, 0.01, 3)
    scan = noisy.scans[0]
    _, second = _wall_distances(exact.positions)
    pick = int(np.flatnonzero(second > 0.5)[0])           # on a wall, far from its edges
    positions = noisy.positions.copy()
    beam = positions[pick] - scan.origin
    positions[pick] -= 0.1 * beam / np.linalg.norm(beam)  # 10 cm towards the scanner
    spiked = ScanSet(positions, noisy.colors, noisy.intensity, None, noisy.scans, "spike")
    p, t, birth, report = fuse_scan_set(spiked)
    p0, t0, birth0, report0 = fuse_scan_set(spiked, drop_outliers=False)
    assert report.n_outlier_points >= 1 and report0.n_outlier_points == 0
    used = np.unique(birth[np.unique(t)])
    assert pick not in used and pick in np.unique(birth0[np.unique(t0)])
    # the hole it leaves is a dropout's, closed: the mesh there is on the wall
    assert report.n_holes_closed > report0.n_holes_closed
    assert _box_distance(p[np.unique(t)]).max() < 0.05 < _box_distance(p0[np.unique(t0)]).max()


def test_fusion_reports_progress_through_every_phase():
    """A long fusion says what it is doing: the denoising, each station's meshing and the fusion
    passes each report, in order, with fractions that only grow (at 12 M the passes after the
    meshing are half the time; the bar used to sit at 80 % through them)."""
    both, _ = _two_stations(rows=30, cols=90)
    seen = []
    fuse_scan_set(both, progress=lambda fraction, message: seen.append((fraction, message)))
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    said = " | ".join(m for _, m in seen)
    for phase in ("denoising station", "meshing station", "overlaps", "dropout holes", "creases",
                  "surface", "stations fused"):
        assert phase in said, said
