"""Scan meshing in the angular domain: synthetic scans from a known origin, and the real pump.

The synthetic scanner below casts a (rows x columns) beam grid from a station inside a box
room (optionally with a box-shaped occluder) or in front of a sphere, in closed form, so each
point knows which surface it lies on. A correct mesh then has holes only where no beam
returned, never joins the occluder to the wall behind it, and faces the scanner.
"""

import math

import numpy as np
import pytest

from addon.core.scanmesh import angular_step, grid_triangles, mesh_scan_set
from addon.core.scanset import Scan, ScanSet

ROOM_LO = np.array([-4.0, -3.0, -1.5])
ROOM_HI = np.array([6.0, 5.0, 2.5])
OCC_LO = np.array([1.0, -0.5, -0.8])        # a floating box 1 m in front of the scanner
OCC_HI = np.array([1.6, 0.5, 1.0])


def _slab_hit(origin, dirs, lo, hi, inside):
    """Ray / axis-aligned box distance: exit distance when inside, entry distance otherwise."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / dirs
        t2 = (hi - origin) / dirs
    near = np.nanmax(np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2)), axis=1)
    far = np.nanmin(np.where(np.isnan(t1), np.inf, np.maximum(t1, t2)), axis=1)
    if inside:
        return far
    hit = (near <= far) & (near > 0)
    return np.where(hit, near, np.inf)


def _beams(rows, cols, el_range=(-50.0, 70.0), az_range=None, yaw=0.0):
    if az_range is None:
        az = np.arange(cols) * (2 * np.pi / cols)
    else:
        az = np.radians(np.linspace(az_range[0], az_range[1], cols))
    el = np.radians(np.linspace(el_range[0], el_range[1], rows))
    A, E = np.meshgrid(az, el)               # row = elevation (row 0 lowest), column = azimuth
    local = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return local, rotation


def room_scan(rows=60, cols=180, origin=(0.2, 0.4, 0.1), yaw=0.3, occluder=False, dropout=0.0,
              seed=0, structured=True):
    """One station inside the room. Returns (ScanSet, surface label per point)."""
    origin = np.asarray(origin, float)
    local, rotation = _beams(rows, cols, yaw=yaw)
    dirs = local @ rotation.T
    t = _slab_hit(origin, dirs, ROOM_LO, ROOM_HI, inside=True)
    label = np.zeros(len(t), np.int64)
    if occluder:
        t_occ = _slab_hit(origin, dirs, OCC_LO, OCC_HI, inside=False)
        label = np.where(t_occ < t, 1, 0)
        t = np.minimum(t, t_occ)
    keep = np.random.default_rng(seed).random(len(t)) >= dropout
    cells = np.flatnonzero(keep)
    points = origin + dirs[cells] * t[cells, None]
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = origin
    colors = (np.arange(len(cells))[:, None] % 251 * np.array([1, 3, 7]) % 256).astype(np.uint8)
    scan = Scan("room", pose, origin, 0, len(cells), (rows, cols) if structured else None,
                cells.astype(np.int64) if structured else None)
    scan_set = ScanSet(points, colors, np.linspace(0, 1, len(cells), dtype=np.float32), None,
                       [scan], "synthetic-room")
    return scan_set, label[cells]


def _normals(positions, triangles):
    p0 = positions[triangles[:, 0]]
    return np.cross(positions[triangles[:, 1]] - p0, positions[triangles[:, 2]] - p0)


def _boundary_edges(triangles):
    tails = triangles.ravel()
    heads = triangles[:, [1, 2, 0]].ravel()
    directed = set(zip(tails.tolist(), heads.tolist()))
    return [(a, b) for a, b in directed if (b, a) not in directed]


def _faces_scanner(positions, triangles, origin):
    return (np.einsum("ij,ij->i", _normals(positions, triangles),
                      origin - positions[triangles[:, 0]]) > 0).all()


# --- structured grid ------------------------------------------------------------------------

def test_grid_room_full_turn_is_closed_except_elevation_limits():
    rows, cols = 40, 120
    scan_set, _ = room_scan(rows, cols)
    positions, triangles, birth = mesh_scan_set(scan_set)
    assert triangles.dtype == np.int32 and birth.dtype == np.int32
    assert len(triangles) == 2 * (rows - 1) * cols            # every quad, seam included
    boundary = _boundary_edges(triangles)
    assert len(boundary) == 2 * cols                          # only the top and bottom rows
    cell = scan_set.scans[0].grid_index[birth]
    edge_rows = {int(cell[v] // cols) for e in boundary for v in e}
    assert edge_rows == {0, rows - 1}
    assert _faces_scanner(positions, triangles, scan_set.scans[0].origin)
    assert (positions == scan_set.positions[birth]).all()


def test_grid_dropouts_leave_holes_only_at_missing_cells():
    rows, cols = 40, 120
    scan_set, _ = room_scan(rows, cols, dropout=0.02, seed=3)
    positions, triangles, birth = mesh_scan_set(scan_set)
    cell = scan_set.scans[0].grid_index[birth]
    present = np.zeros(rows * cols, bool)
    present[scan_set.scans[0].grid_index] = True
    for a, b in _boundary_edges(triangles):
        # a hole edge must touch a missing cell or the elevation limits
        ra, ca = divmod(int(cell[a]), cols)
        rb, cb = divmod(int(cell[b]), cols)
        around = {(r % rows, c % cols) for r in range(min(ra, rb) - 1, max(ra, rb) + 2)
                  for c in range(min(ca, cb) - 1, max(ca, cb) + 2) if 0 <= r < rows}
        assert ra in (0, rows - 1) and rb in (0, rows - 1) or not all(present[r * cols + c] for r, c in around)


def test_grid_occluder_is_cut_from_the_wall_behind():
    scan_set, label = room_scan(60, 240, occluder=True)
    positions, triangles, birth = mesh_scan_set(scan_set)
    tri_label = label[birth][triangles]
    assert (tri_label == tri_label[:, :1]).all(), "a triangle joins the pillar to the wall"
    assert (tri_label == 1).all(axis=1).sum() > 50          # the pillar itself is meshed
    # without the filter the discontinuity would be bridged
    _, raw, raw_birth = mesh_scan_set(scan_set, max_edge_factor=None, max_incidence_deg=None)
    raw_label = label[raw_birth][raw]
    assert not (raw_label == raw_label[:, :1]).all()


def test_grid_triangles_three_of_four_and_diagonal():
    #  c---d      points: a=(0,0) b=(1,0) c=(0,1) d=(1,1) with d lifted: the b-c diagonal is
    #  |   |      shorter in 3D, so the quad splits along b-c
    #  a---b
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 3.0]])
    tris = grid_triangles((2, 2), np.array([0, 1, 2, 3]), points)
    assert sorted(map(sorted, tris.tolist())) == [[0, 1, 2], [1, 2, 3]]
    tris = grid_triangles((2, 2), np.array([0, 1, 3]), points[[0, 1, 3]])   # c missing
    assert sorted(map(sorted, tris.tolist())) == [[0, 1, 2]]
    assert len(grid_triangles((2, 2), np.array([0, 3]), points[[0, 3]])) == 0


def test_angular_step_matches_the_beam_spacing():
    scan_set, _ = room_scan(50, 200)
    scan = scan_set.scans[0]
    tris = grid_triangles(scan.grid_shape, scan.grid_index, scan_set.positions)
    step = angular_step(scan_set.positions - scan.origin, tris)
    el_step = math.radians(120.0 / 49)
    az_step = 2 * math.pi / 200
    assert min(el_step, az_step) * 0.5 < step < max(el_step, az_step) * 1.5


# --- unstructured: spherical Delaunay ------------------------------------------------------------

def test_spherical_room_seam_closed_and_occluder_cut():
    rows, cols = 50, 200
    scan_set, label = room_scan(rows, cols, occluder=True, structured=False)
    order = np.random.default_rng(1).permutation(scan_set.n_points)
    scan_set = scan_set.subset(np.ones(scan_set.n_points, bool))
    scan_set.positions = scan_set.positions[order]
    scan_set.colors = scan_set.colors[order]
    label = label[order]
    positions, triangles, birth = mesh_scan_set(scan_set, projection="spherical")
    origin = scan_set.scans[0].origin
    assert _faces_scanner(positions, triangles, origin)
    tri_label = label[birth][triangles]
    assert (tri_label == tri_label[:, :1]).all()
    # boundary edges lie at the elevation limits or along the pillar's silhouette/shadow
    rotation = scan_set.scans[0].pose[:3, :3]
    local = (positions - origin) @ rotation
    el = np.degrees(np.arctan2(local[:, 2], np.hypot(local[:, 0], local[:, 1])))
    az = np.degrees(np.arctan2(local[:, 1], local[:, 0]))
    pillar_dirs = (np.array([[OCC_LO[0], y, z] for y in (OCC_LO[1], OCC_HI[1]) for z in (OCC_LO[2], OCC_HI[2])])
                   - origin) @ rotation
    pillar_az = np.degrees(np.arctan2(pillar_dirs[:, 1], pillar_dirs[:, 0]))
    margin = 360.0 / cols * 2
    for a, b in _boundary_edges(triangles):
        at_limit = min(el[a], el[b]) < -50 + 3 or max(el[a], el[b]) > 70 - 3
        near_pillar = pillar_az.min() - margin <= az[a] <= pillar_az.max() + margin
        assert at_limit or near_pillar, (az[a], el[a], az[b], el[b])
    # the seam at +-180 degrees is bridged: some triangle has corners on both sides
    spans = np.ptp(az[triangles], axis=1)
    assert (spans > 180).any()
    # most of the grid's quads are found again
    assert len(triangles) > 0.9 * 2 * (rows - 1) * cols * (1 - 0.1)


def test_spherical_partial_scan_uses_the_azimuth_gap():
    local, rotation = _beams(60, 135, az_range=(-170, 100))
    origin = np.zeros(3)
    t = _slab_hit(origin, local, ROOM_LO, ROOM_HI, inside=True)
    points = local * t[:, None]
    scan_set = ScanSet(points, None, None, None, [Scan("partial", np.eye(4), origin, 0, len(points))])
    positions, triangles, _ = mesh_scan_set(scan_set)          # auto: origin inside -> spherical
    az = np.degrees(np.arctan2(positions[:, 1], positions[:, 0]))
    assert np.ptp(az[triangles], axis=1).max() < 30             # nothing bridges the 90-degree gap
    assert len(triangles) > 0.9 * 2 * 59 * 134


def test_sphere_from_outside_drops_grazing_triangles():
    # a unit sphere 5 m away: beams near its silhouette meet it at grazing angles
    centre = np.array([5.0, 0.0, 0.0])
    local, _ = _beams(80, 80, el_range=(-12, 12), az_range=(-12, 12))
    b = local @ centre
    disc = b * b - (centre @ centre - 1.0)
    hit = disc > 0
    t = b[hit] - np.sqrt(disc[hit])
    points = local[hit] * t[:, None]
    scan_set = ScanSet(points, None, None, None, [Scan("ball", np.eye(4), np.zeros(3), 0, len(points))])
    positions, triangles, _ = mesh_scan_set(scan_set, projection="spherical", max_incidence_deg=70)
    normals = _normals(positions, triangles)
    centroids = positions[triangles].mean(axis=1)
    cosine = np.einsum("ij,ij->i", normals, -centroids) / (
        np.linalg.norm(normals, axis=1) * np.linalg.norm(centroids, axis=1))
    assert (cosine >= math.cos(math.radians(70)) - 1e-9).all()
    assert (cosine > 0).all()
    _, all_tris, _ = mesh_scan_set(scan_set, projection="spherical", max_incidence_deg=None,
                                   max_edge_factor=None)
    assert len(all_tris) > len(triangles)


# --- other projections and merging ----------------------------------------------------------

def test_xy_terrain_and_plane_projection():
    rng = np.random.default_rng(0)
    xy = rng.random((500, 2)) * 100 + [4.5e5, 5.2e6]
    z = np.sin(xy[:, 0] / 10) + 0.1 * xy[:, 1] / 100
    points = np.column_stack([xy, z])
    scan_set = ScanSet(points)                      # no stations: identity pose at 0 -> xy
    positions, triangles, birth = mesh_scan_set(scan_set)
    assert len(birth) == 500
    assert (_normals(positions, triangles)[:, 2] > 0).all()
    # a tilted plane seen from a scanner above it
    u, v = rng.random((2, 400))
    plane = np.column_stack([u, v, 0.5 * u + 0.2 * v])
    origin = np.array([0.5, 0.5, 3.0])
    scan_set = ScanSet(plane, None, None, None, [Scan("p", np.eye(4), origin, 0, 400)])
    positions, triangles, _ = mesh_scan_set(scan_set, projection="plane")
    assert _faces_scanner(positions, triangles, origin)
    assert len(triangles) > 700


def test_stations_merge_with_attributes_following_birth():
    first, _ = room_scan(20, 60, origin=(0, 0, 0), seed=1)
    second, _ = room_scan(20, 60, origin=(2, 1, 0.5), yaw=1.0, seed=2)
    from addon.core.scanset import concatenate
    both = concatenate([first, second], "two")
    # fuse=False: each station meshed on its own (the fused default is in test_fuse.py)
    positions, triangles, birth = mesh_scan_set(both, fuse=False)
    n_first = first.n_points
    from_first = birth[triangles] < n_first
    assert (from_first.all(axis=1) | (~from_first).all(axis=1)).all()   # no cross-station triangle
    assert from_first.all(axis=1).any() and (~from_first).all(axis=1).any()
    # attributes follow through birth_vertex back to each station's own arrays
    assert (positions == both.positions[birth]).all()
    mine = birth < n_first
    assert (both.colors[birth[mine]] == first.colors[birth[mine]]).all()
    assert (both.intensity[birth[~mine]] == second.intensity[birth[~mine] - n_first]).all()
    assert (positions[~mine] == second.positions[birth[~mine] - n_first]).all()


def test_progress_and_bad_input():
    scan_set, _ = room_scan(10, 30)
    seen = []
    mesh_scan_set(scan_set, progress=lambda f, message: seen.append(f))
    assert seen[-1] == 1.0
    with pytest.raises(ValueError, match="unknown projection"):
        mesh_scan_set(scan_set, projection="cylinder")
    line = ScanSet(np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)]), source="line.pts")
    with pytest.raises(ValueError, match="line.pts.*collinear"):
        mesh_scan_set(line, projection="xy")
    bad = ScanSet(np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]], float), source="bad.pts")
    with pytest.raises(ValueError, match="bad.pts.*NaN"):
        mesh_scan_set(bad)
    # everything filtered out: a clear message, not an empty mesh
    with pytest.raises(ValueError, match="filtered out"):
        mesh_scan_set(scan_set, max_edge_length=1e-6)


# --- real data -------------------------------------------------------------------------------------

def test_real_pump_ptx_structured(shared_data):
    from addon.formats import read

    scan_set = read(shared_data / "pump-ptx-pts-derived" / "pump_stride2.ptx")
    scan = scan_set.scans[0]
    positions, triangles, birth = mesh_scan_set(scan_set)
    # a range image of ~39 k returns: most quads become two triangles
    assert 1.2 * scan.n_points < len(triangles) < 2.0 * scan.n_points
    assert _faces_scanner(positions, triangles, scan.origin)
    assert (positions == scan_set.positions[birth]).all()
    edges = np.linalg.norm(positions[triangles] - positions[triangles[:, [1, 2, 0]]], axis=2)
    assert edges.max() < 0.5            # no bridge across the pump's depth jumps (metres)
    # the unstructured path (grid ignored) sees the same surface
    _, tri_sph, _ = mesh_scan_set(scan_set, use_grid=False)
    assert 0.8 < len(tri_sph) / len(triangles) < 1.25


def test_real_pump_e57_grid(shared_data):
    from addon.formats import read

    scan_set = read(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57")
    positions, triangles, birth = mesh_scan_set(scan_set)
    assert len(triangles) > 1.2 * scan_set.n_points
    assert scan_set.colors[birth].shape == (len(positions), 3)


# --- "auto" for stations without a grid -----------------------------------------------------------

def test_auto_meshes_a_partial_view_scan_from_its_origin_not_in_xy(shared_data):
    # the real pump as PTS: no grid, no pose, and the scanner (origin 0) stands 0.8 m in front of
    # the points' box. In XY its floor, pump and walls fold together (triangles up to 3.7 m long).
    from addon.formats import read

    scan_set = read(shared_data / "pump-ptx-pts-derived" / "pump_stride2.pts")
    positions, triangles, _ = mesh_scan_set(scan_set)
    spherical = mesh_scan_set(scan_set, projection="spherical")[1]
    assert np.array_equal(triangles, spherical)
    corners = positions[triangles]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    assert longest.max() < 0.5                  # the PTX grid mesh of the same points: 0.28 m
    xy_positions, xy_triangles, _ = mesh_scan_set(scan_set, projection="xy")
    xy_corners = xy_positions[xy_triangles]
    assert np.linalg.norm(xy_corners - np.roll(xy_corners, 1, axis=1), axis=2).max() > 2.0


def _terrain(n_side=120, size=40.0):
    """(n, 3) a rolling terrain over [0, size]^2 in local coordinates, its origin at a corner."""
    g = np.linspace(0.0, size, n_side)
    x, y = np.meshgrid(g, g)
    z = 0.8 * np.sin(x / 5.0) * np.cos(y / 7.0)
    rng = np.random.default_rng(3)
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()]) + rng.normal(0, 0.01, (n_side * n_side, 3))


def test_auto_meshes_terrain_in_xy_even_with_its_origin_among_the_points():
    points = _terrain()
    scan_set = ScanSet(points, None, None, None, [Scan("tile", np.eye(4), np.zeros(3), 0, len(points))])
    triangles = mesh_scan_set(scan_set)[1]
    assert np.array_equal(triangles, mesh_scan_set(scan_set, projection="xy")[1])


def test_auto_takes_xy_for_an_origin_far_from_the_points():
    points = _terrain() + np.array([637_000.0, 849_000.0, 120.0])    # projected coordinates
    scan_set = ScanSet(points, None, None, None, [Scan("tile", np.eye(4), np.zeros(3), 0, len(points))])
    triangles = mesh_scan_set(scan_set)[1]
    assert np.array_equal(triangles, mesh_scan_set(scan_set, projection="xy")[1])


def test_auto_falls_back_to_spherical_when_xy_is_degenerate():
    # a wall seen square on: in XY its points lie on one line, so only the beams can mesh it
    rng = np.random.default_rng(4)
    x, z = rng.uniform(0.0, 4.0, 3000), rng.uniform(0.0, 3.0, 3000)
    wall = np.column_stack([x, np.zeros_like(x), z])
    origin = np.array([2.0, -3.0, 1.5])
    scan_set = ScanSet(wall, None, None, None, [Scan("wall", np.eye(4), origin, 0, len(wall))])
    positions, triangles, _ = mesh_scan_set(scan_set)
    assert np.array_equal(triangles, mesh_scan_set(scan_set, projection="spherical")[1])
    assert len(triangles) > 1.8 * len(wall) and _faces_scanner(positions, triangles, origin)
    with pytest.raises(ValueError, match="collinear"):
        mesh_scan_set(scan_set, projection="xy")
    # no domain works (every point on one line): the error of the full triangulation, by name
    line = ScanSet(np.column_stack([np.linspace(0, 5, 50), np.zeros(50), np.zeros(50)]),
                   None, None, None, [Scan("line", np.eye(4), origin, 0, 50)], source="line.pts")
    with pytest.raises(ValueError, match="line.pts"):
        mesh_scan_set(line)


def test_fusion_options_reach_fuse_scan_set_and_unknown_ones_are_named():
    from addon.core.fuse import fuse_scan_set

    from addon.core.scanset import concatenate

    first, _ = room_scan(30, 90, origin=(0, 0, 0), seed=1, dropout=0.01)
    second, _ = room_scan(30, 90, origin=(2, 1, 0.5), yaw=1.0, seed=2, dropout=0.01)
    both = concatenate([first, second], "two")
    zipped = mesh_scan_set(both, fusion_options={"one_sided_borders": True, "zipper": True})
    direct = fuse_scan_set(both, one_sided_borders=True, zipper=True)
    assert np.array_equal(zipped[1], direct[1]) and np.array_equal(zipped[0], direct[0])
    plain = mesh_scan_set(both, fusion_options={"one_sided_borders": False, "zipper": False})
    assert not np.array_equal(plain[1], zipped[1])
    with pytest.raises(ValueError, match="fusion_options.*'zipers'"):
        mesh_scan_set(both, fusion_options={"zipers": True})
    with pytest.raises(ValueError, match="fusion_options.*'denoise'"):
        mesh_scan_set(both, fusion_options={"denoise": False})    # a keyword of its own
