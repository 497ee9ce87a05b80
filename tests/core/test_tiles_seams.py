"""The seam check (addon.core.tiles.seam_check): defects near tile borders against the rest."""

import numpy as np
import pytest

from addon.core import tiles

GRID = tiles.TileGrid(0.0, 0.0, 2.0, 2, 2)        # 4 x 4 m in four cells: inner borders x = 2, y = 2
STEP = 0.1


def sheet(x0=0.0, x1=4.0, y0=0.0, y1=4.0, step=STEP):
    """A flat triangulated sheet: (n, 3) positions and (m, 3) triangles, two per square."""
    xs = np.arange(x0, x1 + step / 2, step)
    ys = np.arange(y0, y1 + step / 2, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    positions = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    idx = np.arange(gx.size).reshape(gx.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return positions, np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int32)


def test_border_distance_counts_only_inner_lines():
    xy = np.array([[0.1, 0.3], [1.9, 0.5], [2.05, 3.9], [-5.0, -5.0], [3.0, 2.2]])
    np.testing.assert_allclose(tiles.border_distance(xy, GRID), [1.7, 0.1, 0.05, 7.0, 0.2])
    assert np.isinf(tiles.border_distance(xy, tiles.TileGrid(0.0, 0.0, 2.0, 1, 1))).all()


def test_the_control_grid_runs_midway_between_the_borders():
    control = tiles.control_grid(GRID)
    xy = np.array([[3.0, 0.2], [2.0, 2.0], [1.0, 1.0]])
    np.testing.assert_allclose(tiles.border_distance(xy, control), [0.0, 1.0, 2.0])


def test_a_clean_sheet_looks_the_same_along_the_borders():
    positions, triangles = sheet()
    r = tiles.seam_check(positions, triangles, GRID, band_width=0.2)
    assert r.median_edge == pytest.approx(STEP)
    assert r.border_length == pytest.approx(8.0)
    assert r.band.area + r.away.area == pytest.approx(16.0)
    # the faces whose centroids are within 0.2 m: a band 0.4 m wide along 8 m of border, less
    # the crossing counted once
    assert r.band.area == pytest.approx(8 * 0.4 - 0.4 ** 2)
    assert r.ratio("faces") == pytest.approx(1.0, rel=0.05)
    assert r.along.faces == 0 and r.along.area == 0
    for region in (r.band, r.away):
        assert region.nonmanifold_edges == region.duplicate_faces == region.coincident_vertices == 0
    # the sheet's own rim, where the border lines meet it: 4 ends x 4 edges (midpoints 0.05 and
    # 0.15 m either side)
    assert r.band.open_edges == 16
    assert r.band.open_edges + r.away.open_edges == 4 * 40
    assert r.per_metre("open_edges") == pytest.approx(16 / 8.0)
    # the default band: BAND_EDGES median edges
    assert tiles.seam_check(positions, triangles, GRID).band_width == pytest.approx(tiles.BAND_EDGES * STEP)
    assert any("open_edges" in line for line in r.lines())


def test_a_crack_a_doubled_face_and_a_fold_at_a_border_are_counted_there():
    positions, triangles = sheet()
    clean = tiles.seam_check(positions, triangles, GRID, band_width=0.2)
    # the crack: the two sides of x = 2 meshed with their own copies of the cut's vertices
    on_cut = np.flatnonzero(np.isclose(positions[:, 0], 2.0))
    copy = np.arange(len(positions))
    copy[on_cut] = len(positions) + np.arange(len(on_cut))
    right = positions[triangles].mean(axis=1)[:, 0] > 2.0
    cracked = triangles.copy()
    cracked[right] = copy[triangles[right]]
    cracked_positions = np.r_[positions, positions[on_cut]]
    r = tiles.seam_check(cracked_positions, cracked, GRID, band_width=0.2)
    n_cut_edges = len(on_cut) - 1
    assert r.band.open_edges - clean.band.open_edges == 2 * n_cut_edges
    assert r.away.open_edges == clean.away.open_edges
    assert r.band.coincident_vertices == len(on_cut) and r.away.coincident_vertices == 0
    assert r.ratio("open_edges") > 3 * clean.ratio("open_edges")
    # a face made by both tiles, once with the vertices merged and once with its own copies
    near = np.flatnonzero(tiles.border_distance(positions[triangles].mean(axis=1), GRID) < 0.1)
    far = np.flatnonzero(tiles.border_distance(positions[triangles].mean(axis=1), GRID) > 0.5)
    extra_positions = positions[triangles[near[1]]]
    doubled = np.r_[triangles, triangles[near[:1]], len(positions) + np.arange(3)[None]]
    r = tiles.seam_check(np.r_[positions, extra_positions], doubled, GRID, band_width=0.2)
    assert r.band.duplicate_faces == 2 and r.away.duplicate_faces == 0
    # a fold: a third face on an edge far from the borders (and from the sheet's rim)
    far = np.argmin(np.linalg.norm(positions[triangles].mean(axis=1)[:, :2] - 1.0, axis=1))
    a, b = triangles[far, :2]
    folded = np.r_[triangles, [[a, b, len(positions)]]]
    r = tiles.seam_check(np.r_[positions, [[positions[a, 0], positions[a, 1], 0.1]]], folded, GRID, 0.2)
    assert r.away.nonmanifold_edges == 1 and r.band.nonmanifold_edges == 0
    assert r.ratio("nonmanifold_edges") == 0.0


def test_a_wall_in_a_border_plane_is_along_the_border_not_across_it():
    floor_p, floor_t = sheet()
    # a wall standing in the plane x = 2, 1 m high, 0.1 m cells: inside the band over all its area
    wall_p, wall_t = sheet(0.0, 1.0, 0.0, 4.0)
    wall_p = np.c_[np.full(len(wall_p), 2.0), wall_p[:, 1], wall_p[:, 0]]
    positions = np.r_[floor_p, wall_p]
    triangles = np.r_[floor_t, wall_t + len(floor_p)]
    floor = tiles.seam_check(floor_p, floor_t, GRID, band_width=0.2)
    r = tiles.seam_check(positions, triangles, GRID, band_width=0.2)
    assert r.along.area == pytest.approx(4.0) and r.along.faces == len(wall_t)
    assert r.band.area == pytest.approx(floor.band.area) and r.band.faces == floor.band.faces
    # the wall's rim is its own: its open edges count along, the floor's rates stay as they were
    assert r.along.open_edges == 2 * (10 + 40)
    assert r.band.open_edges == floor.band.open_edges
    assert r.ratio("faces") == pytest.approx(floor.ratio("faces"))


def test_a_dense_strip_along_a_border_shows_in_the_face_rate():
    coarse_p, coarse_t = sheet(step=0.2)
    fine_p, fine_t = sheet(1.8, 2.2, 0.0, 4.0, step=0.05)
    keep = np.abs(coarse_p[coarse_t].mean(axis=1)[:, 0] - 2.0) > 0.2
    positions = np.r_[coarse_p, fine_p]
    triangles = np.r_[coarse_t[keep], fine_t + len(coarse_p)]
    r = tiles.seam_check(positions, triangles, tiles.TileGrid(0.0, 0.0, 2.0, 2, 1), band_width=0.2)
    assert r.ratio("faces") > 10


def test_bad_meshes_are_refused():
    positions, triangles = sheet()
    with pytest.raises(ValueError, match="no faces"):
        tiles.seam_check(positions, triangles[:0], GRID)
    with pytest.raises(ValueError, match="not one of the"):
        tiles.seam_check(positions, triangles + len(positions), GRID)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        tiles.seam_check(positions[:, :2], triangles, GRID)
    with pytest.raises(ValueError, match="band width"):
        tiles.seam_check(positions, triangles, GRID, band_width=-1.0)


def test_a_small_tiled_run_has_no_doubled_faces_and_no_crack_at_its_borders(tmp_path, capsys):
    from addon.core.demo import simulate_demo
    from addon.core.scanmesh import mesh_scan_set
    from addon.core.simplify import simplify
    from addon.formats import tiled

    out = tmp_path / "site.ply"
    assert tiled.main(["demo:40000", str(out), "--tile-size", "6", "--ratio", "0.5", "--keep",
                       "--check-seams"]) == 0
    assert "nonmanifold_edges" in capsys.readouterr().out
    store = tmp_path / "site.ply.tiles" / "tiles"
    grid = tiles.TileStore(store).grid
    assert grid.nx * grid.ny > 1
    r, control = tiled.check_seams(out, store, control=True)
    assert control.band_width == r.band_width
    assert r.band.duplicate_faces == 0 and r.away.duplicate_faces == 0
    # the same scan meshed and simplified in memory: its open edges near those lines are the
    # scene's own (windows, dropouts); the tiled mesh may have no more there
    small = simulate_demo(40_000).scan_set
    p, t = mesh_scan_set(small, split_creases=False)[:2]
    p, t = simplify(p, t, target_ratio=0.5)[:2]
    mem = tiles.seam_check(p, t, grid, band_width=r.band_width)
    assert r.band.open_edges <= 1.2 * mem.band.open_edges + 5, (r.lines(), mem.lines())
    assert r.band.faces <= 1.3 * mem.band.faces
    # the check alone, on the file made earlier
    assert tiled.main([str(store), str(out), "--only-check", "--band", repr(r.band_width)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[1:1 + len(r.lines())] == r.lines() and printed[-len(r.lines()):] == control.lines()
    assert tiled.main([str(store), str(tmp_path / "none.ply"), "--only-check"]) == 1
