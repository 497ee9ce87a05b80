"""Scan files streamed into tiles (addon.formats.stream, tiled.split_file) against the readers."""

import numpy as np
import pytest

from addon.core import tiles
from addon.core.demo import simulate_demo
from addon.formats import ScanFormatError, read, write
from addon.formats.stream import stream_scan
from addon.formats.text import format_rows
from addon.formats.tiled import main, split_file

TILE = 6.0


@pytest.fixture(scope="module")
def demo():
    # over one parse block (262,144 lines), so the files stream in several chunks
    return simulate_demo(300_000).scan_set


@pytest.fixture(scope="module")
def files(demo, tmp_path_factory):
    folder = tmp_path_factory.mktemp("scans")
    paths = {"ptx": folder / "demo.ptx", "pts": folder / "demo.pts", "xyz": folder / "demo.xyz"}
    write(paths["ptx"], demo)
    write(paths["pts"], demo)
    rows = np.column_stack([demo.positions, demo.colors, demo.intensity])
    paths["xyz"].write_bytes(b"x y z r g b intensity\n" + format_rows(rows, (6, 6, 6, 0, 0, 0, 4)))
    return paths


def check_tiles(store, scan_set):
    """Every tile holds exactly the file's points of its cell plus the margin, as the reader
    reads them, and every point lies in one cell's tile."""
    g, m = store.grid, store.margin
    ix, iy = g.cell_of(scan_set.positions)
    lo_x, lo_y = g.cell_of(scan_set.positions - m)
    hi_x, hi_y = g.cell_of(scan_set.positions + m)
    own = 0
    for key in store.keys():
        part, gid = store.scan_set(key)
        want = np.flatnonzero((lo_x <= key[0]) & (key[0] <= hi_x) & (lo_y <= key[1]) & (key[1] <= hi_y))
        np.testing.assert_array_equal(np.sort(gid), want)
        np.testing.assert_array_equal(part.positions, scan_set.positions[gid])
        if scan_set.colors is not None:
            np.testing.assert_array_equal(part.colors, scan_set.colors[gid])
        if scan_set.intensity is not None:
            np.testing.assert_allclose(part.intensity, scan_set.intensity[gid], atol=1e-6)
        for scan in part.scans:
            src = next(s for s in scan_set.scans if s.name == scan.name)
            np.testing.assert_allclose(scan.pose, src.pose)
            if src.grid_index is None:
                assert scan.grid_shape == src.grid_shape and scan.grid_index is None
            else:
                # the station's cells, in the window of its range image that the tile uses
                shape, cells = tiles.crop_grid(src.grid_shape, src.grid_index[gid[scan.slice] - src.start])
                assert scan.grid_shape == shape
                np.testing.assert_array_equal(scan.grid_index, cells)
        own += int(((ix[gid] == key[0]) & (iy[gid] == key[1])).sum())
    assert own == scan_set.n_points == store.n_points


@pytest.mark.parametrize("kind", ["ptx", "pts", "xyz"])
def test_text_files_stream_into_the_tiles_the_reader_gives(files, kind, tmp_path):
    path = files[kind]
    sizes = []
    transform = stream_scan(path, lambda chunk: sizes.append(chunk.n_points))
    assert len(sizes) > 1 and max(sizes) <= 1 << 18          # never the whole file at once
    assert transform is not None
    store = split_file(path, tmp_path / "tiles", TILE)
    whole = read(path)
    assert sum(sizes) == whole.n_points
    check_tiles(store, whole)
    # the grid starts on a multiple of the tile size and covers the points' own cells
    assert store.grid.x0 % TILE == 0 and store.grid.y0 % TILE == 0
    assert len(store.keys()) == len(store.counts) and store.grid.nx * store.grid.ny >= len(store.counts)


def test_a_streamed_split_turns_the_up_axis_as_the_reader_does(files, tmp_path):
    """``up_axis`` turns each streamed chunk as :func:`read` turns the whole scan (points, the
    stations' poses and origins); the store records it, so a resumed job never reuses a split
    made with another axis."""
    from addon.formats.tiled import _split_of

    path = files["ptx"]
    store = split_file(path, tmp_path / "tiles", TILE, up_axis="Y")
    whole = read(path, up_axis="Y")
    check_tiles(store, whole)
    assert store.manifest["up_axis"] == "Y"
    for info, scan in zip(store.manifest["stations"], whole.scans):
        np.testing.assert_allclose(info["origin"], scan.origin, atol=1e-9)
        np.testing.assert_allclose(info["pose"], scan.pose, atol=1e-9)
    assert _split_of(tmp_path / "tiles", str(path), "Y") is not None
    assert _split_of(tmp_path / "tiles", str(path), "Z") is None
    with pytest.raises(ValueError, match="up axis must be one of"):
        stream_scan(path, lambda chunk: None, up_axis="W")


@pytest.mark.parametrize("name", ["las-autzen/autzen_trim.las", "las-autzen/autzen_trim.laz",
                                  "e57-pump/pumpAVisualReferenceImage.e57",
                                  "pump-ptx-pts-derived/pump_stride2.ptx"])
def test_real_files_stream_into_tiles(shared_data, name, tmp_path):
    path = shared_data / name
    whole = read(path)
    size = float(np.ptp(whole.positions[:, :2], axis=0).max()) / 3 + 1e-3
    store = split_file(path, tmp_path / "tiles", size, margin=min(1.0, size / 4))
    assert len(store.counts) > 1
    check_tiles(store, whole)


def test_a_bad_line_stops_the_split_with_the_readers_message(files, tmp_path):
    lines = files["xyz"].read_bytes().splitlines(True)
    bad = tmp_path / "bad.xyz"
    lines[280_000] = b"1.0 2.0 oops 1 2 3 0.5\n"
    bad.write_bytes(b"".join(lines))
    with pytest.raises(ScanFormatError) as whole:
        read(bad)
    with pytest.raises(ScanFormatError) as streamed:
        split_file(bad, tmp_path / "tiles", TILE)
    assert str(streamed.value) == str(whole.value) and "line 280001" in str(whole.value)
    # the command reports it and leaves no work folder behind
    out = tmp_path / "bad.ply"
    assert main([str(bad), str(out), "--tile-size", "6"]) == 1
    assert not out.exists() and not (tmp_path / "bad.ply.tiles").exists()


def test_open_grid_renumbers_tiles_from_zero(tmp_path):
    # points at negative coordinates, in two chunks that reach different cells
    from addon.core.scanset import Scan, ScanSet

    rng = np.random.default_rng(1)
    pts = rng.uniform(-13.0, 4.0, (2000, 3))
    writer = tiles.TileWriter(tmp_path / "t", None, 0.5, "test", tile_size=5.0)
    for a, b in ((0, 700), (700, 2000)):
        writer.add(ScanSet(pts[a:b], None, None, None, [Scan("s", np.eye(4), np.zeros(3), 0, b - a)], "t"))
    store = writer.close()
    assert (store.grid.x0, store.grid.y0, store.grid.nx, store.grid.ny) == (-15.0, -15.0, 4, 4)
    check_tiles(store, ScanSet(pts, None, None, None, [Scan("s", np.eye(4), np.zeros(3), 0, 2000)], "t"))
    assert not any(p.name.startswith("move_") for p in (tmp_path / "t").iterdir())


def test_streamed_demo_ptx_reads_as_the_demo(tmp_path):
    # written chunk by chunk (tiles.stream_demo), read back whole: the same points, grid and colours
    path = tmp_path / "demo.ptx"
    assert main(["demo:20000", str(path)]) == 0
    back = read(path)
    demo = simulate_demo(20_000).scan_set
    assert back.n_points == demo.n_points and [s.name for s in back.scans] == [f"demo_{k}" for k in range(len(demo.scans))]
    for a, b in zip(back.scans, demo.scans):
        assert a.grid_shape == b.grid_shape
        oa, ob = np.argsort(a.grid_index), np.argsort(b.grid_index)
        np.testing.assert_array_equal(a.grid_index[oa], b.grid_index[ob])
        np.testing.assert_allclose(back.positions[a.slice][oa], demo.positions[b.slice][ob], atol=2e-6)
        np.testing.assert_array_equal(back.colors[a.slice][oa], demo.colors[b.slice][ob])


def test_resume_reuses_the_split_and_tiles_of_the_same_file(tmp_path, capsys):
    import os

    scan = tmp_path / "small.ptx"
    write(scan, simulate_demo(40_000).scan_set)
    out = tmp_path / "site.ply"
    args = [str(scan), str(out), "--tile-size", "6", "--ratio", "0.5", "--keep"]
    assert main(args) == 0
    whole = out.read_bytes()
    capsys.readouterr()
    assert main(args + ["--resume"]) == 0
    said = capsys.readouterr().out
    assert "made earlier, reused" in said
    tile_lines = [line for line in said.splitlines() if line.startswith("tile ")]
    assert tile_lines and all("reused" in line for line in tile_lines)
    assert out.read_bytes() == whole
    # the file changed since the split: it is split and meshed again
    st = os.stat(scan)
    os.utime(scan, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert main(args + ["--resume"]) == 0
    said = capsys.readouterr().out
    assert "made earlier" not in said and "reused" not in said
    assert out.read_bytes() == whole
