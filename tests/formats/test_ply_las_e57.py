"""PLY (ASCII / binary LE / BE, Stanford .conf), LAS/LAZ and E57 readers, PLY export, filters."""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet
from addon.formats import ScanFormatError, read, write

HEADER = """ply
format {fmt} 1.0
comment test
element vertex 3
property float x
property float y
property double z
property uchar red
property uchar green
property uchar blue
property float intensity
property float nx
property float ny
property float nz
element face 1
property list uchar int vertex_indices
end_header
"""
ROWS = [(0.5, 1.0, -2.0, 255, 0, 10, 0.25, 0, 0, 1),
        (1.5, 2.0, 3.0, 0, 128, 20, 0.5, 0, 1, 0),
        (-4.0, 0.0, 1e-3, 1, 2, 3, 1.0, 1, 0, 0)]
DTYPE = [("x", "f4"), ("y", "f4"), ("z", "f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
         ("intensity", "f4"), ("nx", "f4"), ("ny", "f4"), ("nz", "f4")]


def make_ply(tmp_path, fmt):
    path = tmp_path / f"{fmt}.ply"
    head = HEADER.format(fmt=fmt).encode()
    if fmt == "ascii":
        body = "".join(" ".join(str(v) for v in r) + "\n" for r in ROWS) + "3 0 1 2\n"
        path.write_bytes(head + body.encode())
    else:
        e = "<" if fmt == "binary_little_endian" else ">"
        table = np.array(ROWS, dtype=[(n, e + t) for n, t in DTYPE])
        face = np.array([3], np.uint8).tobytes() + np.array([0, 1, 2], e + "i4").tobytes()
        path.write_bytes(head + table.tobytes() + face)
    return path


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_formats_agree(tmp_path, fmt):
    s = read(make_ply(tmp_path, fmt))
    expected = np.array([r[:3] for r in ROWS])
    np.testing.assert_allclose(s.positions, expected, rtol=1e-7)
    assert s.colors.tolist() == [list(r[3:6]) for r in ROWS]
    np.testing.assert_allclose(s.intensity, [0.25, 0.5, 1.0])
    np.testing.assert_allclose(s.normals, [r[7:] for r in ROWS])


def test_ply_binary_export_round_trip(tmp_path):
    s = read(make_ply(tmp_path, "ascii"))
    write(tmp_path / "out.ply", s)
    assert (tmp_path / "out.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    t = read(tmp_path / "out.ply")
    np.testing.assert_array_equal(t.positions, s.positions)
    assert (t.colors == s.colors).all()
    np.testing.assert_array_equal(t.intensity, s.intensity)
    np.testing.assert_array_equal(t.normals, s.normals)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]   # no partial file


@pytest.mark.parametrize("edit, match", [
    (lambda h, b: (h.replace("property float nx", "property float128 nx"), b), "unknown property type 'float128'"),
    (lambda h, b: (h.replace("element vertex 3", "element vertex 5"), b), "line 21: vertex line has 4 values, expected 10"),
    (lambda h, b: (h.replace("element vertex 3", "element vertex 5"), b.replace("3 0 1 2\n", "")), "truncated"),
    (lambda h, b: (h, b[:-30]), "line 20: vertex line has 2 values"),
    (lambda h, b: (h.replace("end_header\n", ""), b), "end_header"),
    (lambda h, b: (h.replace("format ascii", "format foo"), b), "unknown PLY format"),
    (lambda h, b: ("", ""), "empty"),
    (lambda h, b: (h, b.replace("1.5", "1.x")), "non-numeric"),
    (lambda h, b: (h, b.replace("1.5", "nan")), "NaN"),
])
def test_ply_bad_input(tmp_path, edit, match):
    good = make_ply(tmp_path, "ascii").read_text()
    head, body = good.split("end_header\n")
    head, body = edit(head + "end_header\n", body)
    path = tmp_path / "bad.ply"
    path.write_text(head + body)
    with pytest.raises(ScanFormatError, match=match) as info:
        read(path)
    assert str(path) in str(info.value)


def test_ply_binary_truncated(tmp_path):
    path = make_ply(tmp_path, "binary_little_endian")
    data = path.read_bytes()
    path.write_bytes(data[:-20])
    with pytest.raises(ScanFormatError, match="truncated"):
        read(path)


def test_ply_unknown_property_line_number(tmp_path):
    path = tmp_path / "u.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty half y\n"
                    "property float z\nend_header\n1 2 3\n")
    with pytest.raises(ScanFormatError, match="line 5.*unknown property type 'half'"):
        read(path)


@pytest.fixture(scope="session")
def bunny(shared_data):
    """The ten Stanford range scans, registered through bun.conf (parsed once per session)."""
    return read(shared_data / "stanford-bunny-range" / "bun.conf")


def test_bunny_counts_and_grid(bunny):
    assert bunny.n_points == 362272
    assert len(bunny.scans) == 10
    assert [s.name for s in bunny.scans[:2]] == ["bun000", "bun045"]
    assert bunny.scans[0].n_points == 40256
    assert all(s.grid_shape == (400, 512) for s in bunny.scans)
    g = bunny.scans[0].grid_index
    assert (np.diff(g) > 0).all()  # vertex order follows the range image
    # Grid neighbours one column apart lie about 0.5 mm apart on the surface.
    p = bunny.positions[bunny.scans[0].slice]
    cell_to_vertex = {c: k for k, c in enumerate(g.tolist())}
    steps = [np.linalg.norm(p[k] - p[cell_to_vertex[c + 1]]) for c, k in list(cell_to_vertex.items())[:2000]
             if c + 1 in cell_to_vertex]
    assert 0.0002 < np.median(steps) < 0.001


def test_bunny_scans_overlap_after_registration(bunny):
    from scipy.spatial import cKDTree

    trees = [cKDTree(bunny.positions[s.slice]) for s in bunny.scans]
    medians = []
    for k, scan in enumerate(bunny.scans):
        queries = bunny.positions[scan.slice][::4]
        # Far points (other side of the bunny) only need to be known as far: cap the search.
        d = np.min([tree.query(queries, distance_upper_bound=5e-3)[0]
                    for j, tree in enumerate(trees) if j != k], axis=0)
        medians.append(np.median(d))
    assert max(medians) < 1e-3, medians
    # The other reading of the quaternion (R p + t) leaves scans far apart: the test can fail.
    scan = bunny.scans[1]
    pose = scan.pose
    local = (bunny.positions[scan.slice] - pose[:3, 3]) @ pose[:3, :3]
    wrong = local @ pose[:3, :3] + pose[:3, 3]
    d, _ = cKDTree(bunny.positions[bunny.scans[0].slice]).query(wrong[::4])
    assert np.median(d) > 5e-3


def test_range_scans_are_seen_from_plus_z_of_their_own_frame(bunny):
    # the scanner of a range image stood above it (+Z of the scan's frame, looking down -Z):
    # there the beams meet the surface from its outer side; the scan's local origin lies inside
    # the bunny, and meshing from there turned 90 % of the triangles inside out
    for scan in bunny.scans:
        local = (bunny.positions[scan.slice] - scan.pose[:3, 3]) @ scan.pose[:3, :3]
        viewpoint = scan.pose[:3, :3].T @ (scan.origin - scan.pose[:3, 3])
        low, high = local.min(axis=0), local.max(axis=0)
        diagonal = np.linalg.norm(high - low)
        np.testing.assert_allclose(viewpoint[:2], (low[:2] + high[:2]) / 2, atol=1e-9)
        assert viewpoint[2] == pytest.approx(high[2] + 5 * diagonal)
        beams = local - viewpoint
        beams /= np.linalg.norm(beams, axis=1, keepdims=True)
        assert beams[:, 2].max() < -0.98        # within 11 degrees of -Z: near-orthographic


def test_bunny_conf_bad_lines(tmp_path, shared_data):
    conf = tmp_path / "x.conf"
    conf.write_text("bmesh missing.ply 0 0 0 0 0 0 1\n")
    with pytest.raises(ScanFormatError, match="not found"):
        read(conf)
    conf.write_text("bmesh a.ply 0 0 0 0 0 1\n")
    with pytest.raises(ScanFormatError, match="line 1"):
        read(conf)


def test_autzen_las_equals_laz_and_8bit_colour(shared_data):
    folder = shared_data / "las-autzen"
    las = read(folder / "autzen_trim.las")
    laz = read(folder / "autzen_trim.laz")
    assert las.n_points == laz.n_points == 110000
    np.testing.assert_array_equal(las.positions, laz.positions)
    assert (las.colors == laz.colors).all()
    np.testing.assert_array_equal(las.intensity, laz.intensity)
    # 8-bit values in 16-bit fields: kept as they are, not divided by 257.
    assert las.metadata["color_bits"] == 8
    assert las.colors[:, 0].min() == 40 and las.colors[:, 0].max() == 236
    # International feet in the file (WKT UNIT["foot",0.3048]), metres after reading.
    assert 636001.7 * 0.3048 < las.positions[:, 0].min() < 636001.8 * 0.3048
    assert "foot" in las.metadata["crs_wkt"]
    assert 0 <= las.intensity.min() and las.intensity.max() <= 1
    small = read(folder / "1.2-with-color.las")
    assert small.n_points == 1065 and small.colors.max() == 249


def test_las_bad_input(tmp_path, shared_data):
    data = (shared_data / "las-autzen" / "1.2-with-color.las").read_bytes()
    (tmp_path / "t.las").write_bytes(data[:len(data) // 2])
    with pytest.raises(ScanFormatError, match="t.las"):
        read(tmp_path / "t.las")
    (tmp_path / "x.las").write_bytes(b"not a las file at all" * 20)
    with pytest.raises(ScanFormatError, match="not a readable LAS"):
        read(tmp_path / "x.las")


def test_e57_pump(shared_data):
    s = read(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57")
    assert s.n_points == 155201
    scan = s.scans[0]
    assert scan.name == "pumpA" and scan.grid_shape == (1074, 345)
    assert len(np.unique(scan.grid_index)) == s.n_points
    np.testing.assert_allclose(scan.pose, np.eye(4))
    assert 0.38 < s.intensity.min() < s.intensity.max() < 0.7
    assert s.colors.dtype == np.uint8
    np.testing.assert_allclose(s.positions.min(axis=0), [-2.904, -5.301, -1.900], atol=2e-3)
    # The derived PTX holds the same values on every second row and column.
    ptx = read(shared_data / "pump-ptx-pts-derived" / "pump_stride2.ptx")
    rows, cols = np.divmod(scan.grid_index, 345)
    even = (rows % 2 == 0) & (cols % 2 == 0)
    assert even.sum() == ptx.n_points


def test_unreadable_e57(tmp_path, shared_data):
    (tmp_path / "bad.e57").write_bytes(b"ASTM-E57" + b"\x00" * 2000)
    with pytest.raises(ScanFormatError, match="bad.e57"):
        read(tmp_path / "bad.e57")
    data = (shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57").read_bytes()
    (tmp_path / "cut.e57").write_bytes(data[:100000])
    with pytest.raises(ScanFormatError, match="cut.e57") as err:
        read(tmp_path / "cut.e57")
    assert "\n" not in str(err.value)  # one line, not libE57's pages of debug context


def test_filters(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, size=(10000, 3))
    s = ScanSet(pos, None, None, None, [Scan("a", np.eye(4), np.zeros(3), 0, 6000),
                                        Scan("b", np.eye(4), np.full(3, 10.0), 6000, 10000)], "m")
    write(tmp_path / "f.ply", s)
    every = read(tmp_path / "f.ply", every_nth=10)
    assert every.n_points == 1000
    np.testing.assert_array_equal(every.positions, pos[::10])
    rand = read(tmp_path / "f.ply", random_fraction=0.25, seed=1)
    assert 2200 < rand.n_points < 2800
    assert read(tmp_path / "f.ply", random_fraction=0.25, seed=1).n_points == rand.n_points
    crop = read(tmp_path / "f.ply", crop_min=(0, 0, 0), crop_max=(5, 5, 5))
    assert (crop.positions <= 5).all() and 1000 < crop.n_points < 1500
    vox = read(tmp_path / "f.ply", voxel_size=2.5)
    assert vox.n_points == 64
    assert len(np.unique(np.floor(vox.positions / 2.5), axis=0)) == 64
    rng_s = read(tmp_path / "f.ply", max_range=3.0)  # one station read from PLY: origin at 0
    assert (np.linalg.norm(rng_s.positions, axis=1) <= 3).all()
    from addon.formats.filters import apply_options
    two = apply_options(s, max_range=5.0)
    assert [x.n_points for x in two.scans] == [int((np.linalg.norm(pos[:6000], axis=1) <= 5).sum()),
                                               int((np.linalg.norm(pos[6000:] - 10, axis=1) <= 5).sum())]
    with pytest.raises(ValueError, match="every_nth"):
        read(tmp_path / "f.ply", every_nth=0)


def test_e57_two_rotated_stations(tmp_path):
    """Poses, grids and attributes of several scans survive (written with pye57 via e57_write)."""
    pytest.importorskip("pye57")
    from addon.core.scanset import transform_points
    from addon.formats.e57_write import write_e57

    rng = np.random.default_rng(4)
    parts, scans, cursor = [], [], 0
    for k, angle in enumerate((0.3, -1.2)):
        c, s_ = np.cos(angle), np.sin(angle)
        pose = np.eye(4)
        pose[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
        pose[:3, 3] = [5.0 * k, -2.0, 1.5]
        cells = np.sort(rng.choice(12 * 20, 150, replace=False))
        parts.append(transform_points(pose, rng.uniform(-3, 3, (150, 3))))
        scans.append(Scan(f"st{k}", pose, pose[:3, 3].copy(), cursor, cursor + 150, (12, 20), cells))
        cursor += 150
    src = ScanSet(np.concatenate(parts), rng.integers(0, 256, (300, 3)).astype(np.uint8),
                  rng.random(300).astype(np.float32), None, scans, "mem")
    write_e57(tmp_path / "two.e57", src)
    back = read(tmp_path / "two.e57")
    assert [s.name for s in back.scans] == ["st0", "st1"]
    for a, b in zip(src.scans, back.scans):
        np.testing.assert_allclose(b.pose, a.pose, atol=1e-9)
        assert b.grid_shape == (12, 20)
        oa, ob = np.argsort(a.grid_index), np.argsort(b.grid_index)
        np.testing.assert_array_equal(b.grid_index[ob], a.grid_index[oa])
        np.testing.assert_allclose(back.positions[b.slice][ob], src.positions[a.slice][oa], atol=1e-5)
        np.testing.assert_array_equal(back.colors[b.slice][ob], src.colors[a.slice][oa])
        np.testing.assert_allclose(back.intensity[b.slice][ob], src.intensity[a.slice][oa], atol=1e-4)


def test_ply_has_faces_reads_only_the_header(tmp_path):
    from addon.formats.ply import ply_has_faces
    head = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
    (tmp_path / "mesh.ply").write_bytes(head + b"element face 1\nend_header\n")
    (tmp_path / "noface.ply").write_bytes(head + b"element face 0\nend_header\n")
    (tmp_path / "points.ply").write_bytes(head + b"end_header\n")
    (tmp_path / "junk.ply").write_bytes(b"not a ply at all")
    assert ply_has_faces(tmp_path / "mesh.ply")
    assert not any(ply_has_faces(tmp_path / n) for n in ("noface.ply", "points.ply", "junk.ply", "missing.ply"))
