"""Coordinate systems: units and EPSG from WKT and GeoTIFF keys, LAS units to metres, classes and
returns as point attributes, PLY faces and the CRS written to and read back from PLY."""

import numpy as np
import pytest

from addon.core.scanset import Scan, ScanSet
from addon.formats import georef, read, write

US_FEET_WKT = (
    'COMPD_CS["NAD83(2011) / Oregon GIC Lambert (ft) + NAVD88 height (ftUS)",'
    'PROJCS["NAD83(2011) / Oregon GIC Lambert (ft)",GEOGCS["NAD83(2011)",DATUM["NAD83_2011",'
    'SPHEROID["GRS 1980",6378137,298.257222101]],PRIMEM["Greenwich",0],'
    'UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],'
    'UNIT["US survey foot",0.304800609601219,AUTHORITY["EPSG","9003"]],AUTHORITY["EPSG","6557"]],'
    'VERT_CS["NAVD88 height (ftUS)",VERT_DATUM["North American Vertical Datum 1988",2005],'
    'UNIT["US survey foot",0.304800609601219,AUTHORITY["EPSG","9003"]]],AUTHORITY["EPSG","6557"]]')
WKT2_METRES = (
    'PROJCRS["WGS 84 / UTM zone 33N",BASEGEOGCRS["WGS 84",DATUM["World Geodetic System 1984",'
    'ELLIPSOID["WGS 84",6378137,298.257223563,LENGTHUNIT["metre",1]]],'
    'ANGLEUNIT["degree",0.0174532925199433]],CONVERSION["UTM zone 33N",METHOD["Transverse Mercator"]],'
    'CS[Cartesian,2],AXIS["(E)",east,ORDER[1],LENGTHUNIT["metre",1]],'
    'AXIS["(N)",north,ORDER[2],LENGTHUNIT["metre",1]],ID["EPSG",32633]]')


def test_wkt1_autzen_feet(shared_data):
    s = read(shared_data / "las-autzen" / "autzen_trim.las", convert_units=False)
    cs = georef.from_wkt(s.metadata["crs_wkt"])
    assert cs.horizontal == ("foot", 0.3048)
    # The projected unit, not the geographic part's degrees; z has no unit of its own here.
    assert cs.vertical == ("foot", 0.3048) and cs.vertical_assumed
    assert cs.epsg is None          # user-defined Lambert: the WKT is what identifies it


def test_wkt_compound_us_survey_feet_and_epsg():
    cs = georef.from_wkt(US_FEET_WKT)
    assert cs.horizontal == ("US survey foot", pytest.approx(1200 / 3937))
    assert cs.vertical == ("US survey foot", pytest.approx(1200 / 3937))
    assert not cs.vertical_assumed and cs.epsg == 6557


def test_wkt2_axis_units_and_id():
    cs = georef.from_wkt(WKT2_METRES)
    assert cs.horizontal == ("metre", 1.0) and cs.epsg == 32633


def test_geokeys_units_and_codes():
    cs = georef.from_geokeys({3072: 2992, 3076: 9002})
    assert cs.horizontal == ("foot", 0.3048) and cs.epsg == 2992 and cs.vertical_assumed
    cs = georef.from_geokeys({3072: 32767, 3076: 9003, 4099: 9001})
    assert cs.horizontal[0] == "US survey foot" and cs.vertical == ("metre", 1.0)
    assert cs.epsg is None
    cs = georef.from_geokeys({3076: 32767, 3077: 1}, doubles=[0.0, 0.2])
    assert cs.horizontal == ("user-defined unit", 0.2)


@pytest.mark.parametrize("text", ['PROJCS["a",UNIT["foot",0.3048]', 'PROJCS["a"]]', '[x]', ''])
def test_bad_wkt_is_a_value_error(text):
    with pytest.raises(ValueError):
        georef.from_wkt(text)


def test_autzen_in_metres_with_crs_classes_and_returns(shared_data):
    folder = shared_data / "las-autzen"
    feet = read(folder / "autzen_trim.las", convert_units=False)
    metres = read(folder / "autzen_trim.laz")
    np.testing.assert_allclose(metres.positions, feet.positions * 0.3048, rtol=1e-15)
    assert metres.metadata["converted_to_metres"] and not feet.metadata["converted_to_metres"]
    assert metres.metadata["unit_scale"] == (0.3048, 0.3048, 0.3048)
    assert feet.metadata["unit_scale"] == (1.0, 1.0, 1.0)
    # Autzen's ground is 124-159 m above sea level: z was feet too.
    assert 123 < metres.positions[:, 2].min() < metres.positions[:, 2].max() < 159
    assert metres.metadata["crs_wkt"].startswith('PROJCS["NAD_1983_HARN_Lambert_Conformal_Conic"')
    classes = metres.point_attributes["classification"]
    returns = metres.point_attributes["return_number"]
    assert sorted(np.unique(classes)) == [1, 2] and sorted(np.unique(returns)) == [1, 2, 3, 4]
    assert len(classes) == len(returns) == metres.n_points
    # Attributes follow the filters.
    cropped = read(folder / "autzen_trim.laz", crop_min=(-1e9, -1e9, -1e9), crop_max=(1e9, 1e9, 140))
    assert 0 < cropped.n_points < metres.n_points
    np.testing.assert_array_equal(cropped.point_attributes["classification"],
                                  classes[metres.positions[:, 2] <= 140])


def test_las_without_crs_keeps_file_units(shared_data):
    s = read(shared_data / "las-autzen" / "1.2-with-color.las")
    assert s.metadata["crs_wkt"] is None and s.metadata["horizontal_unit"] is None
    assert not s.metadata["converted_to_metres"] and s.positions[:, 0].min() > 635619


def test_bunny_ply_mesh_keeps_its_faces(shared_data):
    s = read(shared_data / "stanford-bunny-mesh" / "bun_zipper.ply")
    assert s.n_points == 35947 and s.triangles.shape == (69451, 3)
    assert s.triangles.dtype == np.int32 and s.triangles.max() < s.n_points
    # A filter keeps the faces whose three corners stay, renumbered.
    half = read(shared_data / "stanford-bunny-mesh" / "bun_zipper.ply",
                crop_min=(-1, -1, -1), crop_max=(1, 1, 0.0))
    assert 0 < len(half.triangles) < len(s.triangles)
    assert half.triangles.max() < half.n_points
    np.testing.assert_array_less(half.positions[half.triangles][..., 2], 1e-12)


def test_ply_polygons_are_fanned_and_bad_corners_refused(tmp_path):
    head = ("ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
            "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n")
    verts = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 0\n"
    (tmp_path / "q.ply").write_text(head + verts + "4 0 1 2 3\n3 1 4 2\n")
    s = read(tmp_path / "q.ply")
    assert s.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]
    (tmp_path / "bad.ply").write_text(head + verts + "3 0 1 9\n3 1 4 2\n")
    with pytest.raises(ValueError, match="bad.ply.*vertex that does not exist"):
        read(tmp_path / "bad.ply")
    # Binary, big endian: the same triangles.
    e = ">"
    body = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 2, 0]], e + "f4").tobytes()
    body += bytes([4]) + np.array([0, 1, 2, 3], e + "i4").tobytes()
    body += bytes([3]) + np.array([1, 4, 2], e + "i4").tobytes()
    (tmp_path / "b.ply").write_bytes(head.replace("ascii", "binary_big_endian").encode() + body)
    assert read(tmp_path / "b.ply").triangles.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]


def test_crs_written_to_ply_and_read_back(tmp_path, shared_data):
    s = read(shared_data / "las-autzen" / "autzen_trim.las", convert_units=False, every_nth=100)
    write(tmp_path / "a.ply", s)
    back = read(tmp_path / "a.ply", convert_units=False)
    assert back.metadata["crs_wkt"] == s.metadata["crs_wkt"]
    np.testing.assert_array_equal(back.positions, s.positions)
    metres = read(tmp_path / "a.ply")
    np.testing.assert_allclose(metres.positions, s.positions * 0.3048)
    plain = ScanSet(np.zeros((1, 3)), scans=[Scan("s", np.eye(4), np.zeros(3), 0, 1)],
                    metadata={"crs_epsg": 32633})
    write(tmp_path / "p.ply", plain)
    assert read(tmp_path / "p.ply").metadata["crs_epsg"] == 32633
