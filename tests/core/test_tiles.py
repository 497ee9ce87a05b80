"""Tiled (out-of-core) meshing and simplification against the in-memory chain on the demo."""

import numpy as np
import pytest

from addon.core import tiles
from addon.formats import tiled
from addon.core.demo import score_mesh, simulate_demo
from addon.core.scanmesh import mesh_scan_set
from addon.core.simplify import simplify

TILE = 8.0          # metres: the 300 k demo theatre (20 x 26 m) in 3 x 4 tiles
GLOBAL_RMS_BOUND = 1.2     # measured 9.09 / 8.24 mm = 1.10 (each tile at the ratio: 11.19 mm, 1.36)


@pytest.fixture(scope="module")
def demo():
    return simulate_demo(300_000).scan_set


@pytest.fixture(scope="module")
def grid(demo):
    return tiles.TileGrid.covering(demo.positions.min(0), demo.positions.max(0), TILE)


def edge_counts(triangles):
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)


def near_border(points, grid, width):
    """(k,) bool: points within ``width`` (x or y) of an inner cell border line."""
    near = np.zeros(len(points), bool)
    for axis, origin, n in ((0, grid.x0, grid.nx), (1, grid.y0, grid.ny)):
        for k in range(1, n):
            near |= np.abs(points[:, axis] - (origin + k * grid.size)) < width
    return near


def seam_report(positions, triangles, grid, width=0.1):
    edges, counts = edge_counts(triangles)
    near = near_border(positions[edges].mean(axis=1), grid, width)
    return {"boundary_near": int(((counts == 1) & near).sum()), "nonmanifold": int((counts > 2).sum()),
            "edges_near": int(near.sum())}


def test_writer_streams_chunks_like_one_split(demo, tmp_path):
    whole = tiles.split_scan_set(demo, tmp_path / "a", TILE, chunk=10**9)
    parts = tiles.split_scan_set(demo, tmp_path / "b", TILE, chunk=37_000)
    assert whole.counts == parts.counts
    # every point lands in its own cell's tile, and the margins add some copies
    assert sum(whole.counts.values()) > demo.n_points
    for key in whole.keys():
        a, ga = whole.scan_set(key)
        b, gb = parts.scan_set(key)
        np.testing.assert_array_equal(ga, gb)
        np.testing.assert_array_equal(a.positions, demo.positions[ga])
        np.testing.assert_array_equal(b.colors, demo.colors[gb])
        assert [(s.name, s.n_points) for s in a.scans] == [(s.name, s.n_points) for s in b.scans]
        for scan in a.scans:
            src = next(s for s in demo.scans if s.name == scan.name)
            # a tile's cells are the station's, in a window of its range image (crop_grid)
            src_r, src_c = np.divmod(src.grid_index[ga[scan.slice] - src.start], src.grid_shape[1])
            r, c = np.divmod(scan.grid_index, scan.grid_shape[1])
            assert scan.grid_shape[0] <= src.grid_shape[0] and scan.grid_shape[1] <= src.grid_shape[1]
            assert len(np.unique(src_r - r)) == 1 and len(np.unique(src_c - c)) == 1
            assert r.min() == 0 and c.max() < scan.grid_shape[1] and r.max() == scan.grid_shape[0] - 1
        ix, iy = whole.grid.cell_of(a.positions)
        # a tile holds points outside its cell only within the margin
        outside = (ix != key[0]) | (iy != key[1])
        if outside.any():
            lo_x = whole.grid.x0 + key[0] * TILE
            lo_y = whole.grid.y0 + key[1] * TILE
            dx = np.maximum(lo_x - a.positions[:, 0], a.positions[:, 0] - (lo_x + TILE))
            dy = np.maximum(lo_y - a.positions[:, 1], a.positions[:, 1] - (lo_y + TILE))
            interior = (ix > 0) & (ix < whole.grid.nx - 1) & (iy > 0) & (iy < whole.grid.ny - 1)
            assert (np.maximum(dx, dy)[outside & interior] <= tiles.DEFAULT_MARGIN + 1e-9).all()


@pytest.mark.parametrize("open_grid", [False, True])
def test_chunk_that_crosses_no_border(tmp_path, open_grid):
    """A chunk wholly inside one cell's interior (so no point reaches a neighbour through the
    margin) is stored whole; it used to raise IndexError (met by the 100 M-point PTX, whose 256 k
    line blocks often lie inside one 2 m tile)."""
    from addon.core.scanset import ScanSet

    rng = np.random.default_rng(3)
    inner = np.c_[rng.uniform(0.7, 1.3, (500, 2)), rng.uniform(0, 3, 500)]       # cell (0, 0), 2 m tiles
    crossing = np.c_[rng.uniform(1.7, 2.3, (500, 2)), rng.uniform(0, 3, 500)]    # near the corner (1, 1)
    grid = None if open_grid else tiles.TileGrid.covering((0.0, 0.0), (4.0, 4.0), 2.0)
    writer = tiles.TileWriter(tmp_path / "t", grid, margin=0.5, source="synthetic", tile_size=2.0)
    writer.add(ScanSet(inner))
    writer.add(ScanSet(crossing))
    store = writer.close()
    counts = store.counts
    assert writer.n_points == 1000
    # the inner points are in cell (0, 0) only; the crossing ones in all four tiles at the corner
    assert sum(counts.values()) == 500 + 4 * 500
    _, gid = store.scan_set(min(counts))
    assert set(range(500)) <= set(gid.tolist())


def test_crop_grid_keeps_cells_and_the_seam():
    rows, cols = 100, 400
    r = np.array([10, 12, 30]); c = np.array([50, 80, 60])
    shape, cells = tiles.crop_grid((rows, cols), r * cols + c)
    assert shape == (21, 31)
    np.testing.assert_array_equal(np.c_[np.divmod(cells, shape[1])], np.c_[r - 10, c - 50])
    # near the first or last column (a full turn's seam): the whole width stays
    for c_near in ([3, 80], [50, cols - 5]):
        shape, cells = tiles.crop_grid((rows, cols), r[:2] * cols + np.array(c_near))
        assert shape == (3, cols)
        np.testing.assert_array_equal(cells % cols, c_near)


def test_cropped_tile_meshes_like_the_whole_image(demo, tmp_path):
    """Cropping a tile's range images changes nothing but their size: the same mesh (the same
    triangles; positions within a micrometre: the denoiser's block fit sums its windows in
    passes over tiles of the image, so a cropped image adds them in another order)."""
    from dataclasses import replace

    store = tiles.split_scan_set(demo, tmp_path / "t", TILE)
    key = max(store.counts, key=store.counts.get)
    cropped, gid = store.scan_set(key)
    whole_scans = []
    for scan in cropped.scans:
        src = next(s for s in demo.scans if s.name == scan.name)
        whole_scans.append(replace(scan, grid_shape=src.grid_shape,
                                   grid_index=src.grid_index[gid[scan.slice] - src.start]))
    whole = replace(cropped, scans=whole_scans)
    assert any(np.prod(s.grid_shape) < np.prod(w.grid_shape) for s, w in zip(cropped.scans, whole_scans))
    a = mesh_scan_set(cropped, split_creases=False)
    b = mesh_scan_set(whole, split_creases=False)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-6)


def test_bad_arguments(demo, tmp_path):
    with pytest.raises(ValueError, match="margin"):
        tiles.split_scan_set(demo, tmp_path / "m", 2.0, margin=1.5)
    with pytest.raises(ValueError, match="tile size"):
        tiles.split_scan_set(demo, tmp_path / "s", 0.0)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        tiles.split_scan_set(demo, tmp_path / "full", TILE)
    with pytest.raises(ValueError, match="not a tile folder"):
        tiles.TileStore(tmp_path / "s")


def test_unsimplified_tiles_give_the_in_memory_mesh(demo, grid, tmp_path):
    # the tiles mesh without the fusion's crease points (their vertices must be scan points to
    # stitch), so the in-memory mesh they match is the one without them
    positions, triangles, birth = mesh_scan_set(demo, split_creases=False)[:3]
    mesh = tiles.run_tiled(demo, tmp_path, TILE, 1.0)
    assert mesh.duplicates == 0
    faces = lambda b, t: set(map(tuple, np.sort(b[t], axis=1).tolist()))  # noqa: E731
    ours, theirs = faces(mesh.birth_vertex, mesh.triangles), faces(birth, triangles)
    # the tiles estimate per-station figures (beam spacing, noise) from their own points, so a
    # few faces differ; the rest are the very same triangles of the same scan points
    assert len(ours & theirs) >= 0.97 * len(theirs)
    assert abs(len(ours) - len(theirs)) <= 0.01 * len(theirs)
    # the folder is cleaned up
    assert not (tmp_path / "tiles").exists() and not (tmp_path / "results").exists()


@pytest.fixture(scope="module")
def in_memory_10(demo):
    # the same chain as the tiles: without the fusion's crease points (see above)
    positions, triangles, birth = mesh_scan_set(demo, split_creases=False)[:3]
    colors = demo.colors[birth]
    return simplify(positions, triangles, target_ratio=0.1, attributes={"colors": colors})[:2]


# "global": one error budget over the stitched mesh (the default); "seam": each tile at the ratio,
# then the seam band (bounded memory), whose RMS is allowed more: flat tiles keep as many faces
# as detailed ones there
@pytest.mark.parametrize("final, rms_bound", [("global", GLOBAL_RMS_BOUND), ("seam", 1.5)])
def test_simplified_tiles_have_no_seams(demo, grid, in_memory_10, tmp_path, final, rms_bound):
    p_mem, t_mem = in_memory_10
    mesh = tiles.run_tiled(demo, tmp_path, TILE, 0.1, final=final)
    mem = seam_report(p_mem, t_mem, grid)
    tiled = seam_report(mesh.positions, mesh.triangles, grid)
    # the seam band is simplified: no dense strip of faces along the tile borders
    assert tiled["edges_near"] <= 1.5 * mem["edges_near"]
    # no cracks: open edges along the borders little more than where the in-memory mesh has
    # holes. 1.10x before the denoising's block fit (455ecca, 597 / 541), 1.30-1.36x since (696,
    # 724 / 534): a tile's noise model, from its own points, differs from the whole station's, so
    # windows near the block fit's threshold take the other fit in one of two overlapping tiles
    assert tiled["boundary_near"] <= 1.4 * mem["boundary_near"]
    assert tiled["nonmanifold"] <= mem["nonmanifold"]
    # two simplified tiles now and then both make a sliver on three locked border vertices, wound
    # opposite ways (a double layer on the cut); stitch() keeps one, and the output has no face
    # twice, whatever the winding or the vertex copies
    assert mesh.duplicates <= 1e-4 * mesh.n_meshed and mesh.conflicts <= 1e-3 * mesh.n_meshed
    checked = tiles.seam_check(mesh.positions, mesh.triangles, grid, 0.1)
    assert checked.band.duplicate_faces == checked.along.duplicate_faces == checked.away.duplicate_faces == 0
    assert abs(len(mesh.triangles) - len(t_mem)) <= 0.05 * len(t_mem)
    # vertices are scan points, colours follow them
    assert mesh.birth_vertex.max() < demo.n_points
    np.testing.assert_array_equal(mesh.attributes["colors"], demo.colors[mesh.birth_vertex])
    rms_mem = score_mesh(p_mem, t_mem).rms_mm
    rms_tiled = score_mesh(mesh.positions, mesh.triangles).rms_mm
    assert rms_tiled <= rms_bound * rms_mem, (rms_tiled, rms_mem)


def test_streamed_demo_is_the_in_memory_demo(tmp_path):
    # 1 M points: more than one block of scanner columns per station
    whole = simulate_demo(1_000_000).scan_set
    chunks = list(tiles.stream_demo(1_000_000))
    assert len(chunks) > len(whole.scans)            # really in pieces
    np.testing.assert_array_equal(np.concatenate([c.positions for c in chunks]), whole.positions)
    np.testing.assert_array_equal(np.concatenate([c.colors for c in chunks]), whole.colors)
    np.testing.assert_array_equal(np.concatenate([c.intensity for c in chunks]), whole.intensity)
    for scan in whole.scans:
        cells = np.concatenate([c.scans[0].grid_index for c in chunks if c.scans[0].name == scan.name])
        np.testing.assert_array_equal(cells, scan.grid_index)
    small = simulate_demo(40_000).scan_set
    streamed = tiles.split_demo(40_000, tmp_path / "s", 6.0)
    assert streamed.n_points == small.n_points
    key = max(streamed.counts, key=streamed.counts.get)
    part, gid = streamed.scan_set(key)
    np.testing.assert_array_equal(part.positions, small.positions[gid])


def test_command_line_writes_the_tiled_mesh(tmp_path, capsys):
    from addon.formats.ply import read_ply

    out = tmp_path / "site.ply"
    assert tiled.main(["demo:40000", str(out), "--tile-size", "6", "--ratio", "0.5"]) == 0
    mesh = read_ply(out)
    assert mesh.triangles is not None and len(mesh.triangles) > 1000
    assert mesh.colors is not None
    assert not (tmp_path / "site.ply.tiles").exists()
    assert "faces" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        tiled.main(["demo:40000", str(tmp_path / "x.obj")])


def test_a_stopped_job_resumes_where_it_stopped(tmp_path):
    small = simulate_demo(40_000).scan_set
    first = tiles.run_tiled(small, tmp_path, 6.0, 0.5, keep=True)
    store = tiles.TileStore(tmp_path / "tiles")
    keys = store.keys()
    assert len(keys) >= 4
    results = [tiles.result_path(store.folder, k, tmp_path / "results") for k in keys]
    # a stop part way: one tile never made, one torn mid-write, one made by another job
    results[0].unlink()
    results[1].write_bytes(results[1].read_bytes()[:100])
    tiles.process_tile(store.folder, keys[2], 0.25, None, tmp_path / "results")
    said = []
    again = tiles.run_tiled(store, tmp_path, 6.0, 0.5, progress=said.append, resume=True)
    reused = ["reused" in line for line in said]
    assert reused[:3] == [False, False, False] and all(reused[3:]), said
    np.testing.assert_array_equal(again.triangles, first.triangles)
    np.testing.assert_array_equal(again.positions, first.positions)
    np.testing.assert_array_equal(again.attributes["colors"], first.attributes["colors"])
    # without resume every tile is made again, whatever is on disk
    said.clear()
    tiles.run_tiled(store, tmp_path, 6.0, 0.5, progress=said.append, keep=True)
    assert not any("reused" in line for line in said)


def test_stitch_keeps_a_face_two_tiles_wound_opposite_ways_once(tmp_path):
    # two tiles made the same border triangle (scan points 0, 1, 2), the second wound the other
    # way; each also has a face of its own across the cut line x = 1
    p = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 0.0], [1.5, 0.5, 0.0]])
    paths = []
    for k, (faces, keep) in enumerate((([[0, 1, 2], [0, 2, 3]], [0, 1, 2, 3]), ([[0, 2, 1], [0, 4, 1]], [0, 1, 2, 4]))):
        renumber = {g: i for i, g in enumerate(keep)}
        path = tmp_path / f"t{k}.npz"
        np.savez(path, positions=p[keep], triangles=np.array([[renumber[g] for g in f] for f in faces], np.int32),
                 gid=np.array(keep, np.int64), border=np.isin(keep, [0, 1, 2]), n_meshed=np.int64(2))
        paths.append(path)
    mesh = tiles.stitch(paths, 1.0)
    assert mesh.duplicates == 1 and len(mesh.triangles) == 3
    faces = {tuple(mesh.birth_vertex[f]) for f in mesh.triangles}
    # the first tile's winding stays
    assert any(set(f) == {0, 1, 2} and f in {(0, 1, 2), (1, 2, 0), (2, 0, 1)} for f in faces)
    r = tiles.seam_check(mesh.positions, mesh.triangles, tiles.TileGrid(0.0, -1.0, 1.0, 2, 1), 0.6)
    assert r.band.duplicate_faces == 0
