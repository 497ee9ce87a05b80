"""The procedural theatre: sizes, validity, materials and markers."""

import numpy as np
import pytest

from addon.core import theatre
from addon.core.theatre import MATERIAL_INDEX, build_theatre


@pytest.fixture(scope="module")
def site():
    return build_theatre()


def test_dimensions_match_the_documented_constants(site):
    lo, hi = site.positions.min(0), site.positions.max(0)
    np.testing.assert_allclose(lo, [-theatre.HALF_WIDTH, 0.0, 0.0])
    np.testing.assert_allclose(hi, [theatre.HALF_WIDTH, theatre.DEPTH, theatre.CEILING_CROWN])


def test_triangles_are_valid_and_not_degenerate(site):
    tris = site.triangles
    assert tris.dtype == np.int32 and tris.shape[1] == 3
    assert tris.min() >= 0 and tris.max() < len(site.positions)
    corners = site.positions[tris]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    assert area.min() > 1e-6
    assert len(site.material_ids) == len(tris)
    assert 20_000 < len(tris) < 200_000


def test_every_part_and_material_is_present(site):
    counts = np.bincount(site.material_ids, minlength=len(site.materials))
    assert (counts > 0).all(), dict(zip([m.name for m in site.materials], counts))
    # Seats are the darkest, markers the brightest surfaces.
    refl = np.array([m.reflectivity for m in site.materials])
    assert refl.argmin() == MATERIAL_INDEX["seat"]
    assert refl.argmax() == MATERIAL_INDEX["marker"]
    assert np.sort(refl)[-2] < 0.75                       # markers stand out by intensity
    assert site.colors().dtype == np.uint8 and site.colors().shape == (len(site.triangles), 3)


def test_seats_fill_the_stalls_and_balconies(site):
    seat = site.material_ids == MATERIAL_INDEX["seat"]
    centres = site.positions[site.triangles[seat]].mean(1)
    # Stalls at floor level and both balcony tiers carry seats.
    for z in (0.0, *theatre.BALCONY_HEIGHTS):
        assert np.count_nonzero((centres[:, 2] > z) & (centres[:, 2] < z + 1.4)) > 500
    assert centres[:, 1].min() > theatre.STAGE_FRONT            # none on the stage
    # The central aisle is free.
    low = centres[:, 2] < 1.0
    assert not np.any(low & (np.abs(centres[:, 0]) < theatre.AISLE_HALF_WIDTH))


def test_markers_are_spheres_of_the_stated_radius(site):
    marker = site.material_ids == MATERIAL_INDEX["marker"]
    vertices = site.positions[np.unique(site.triangles[marker])]
    d = np.linalg.norm(vertices[:, None] - site.marker_centres[None], axis=2).min(1)
    np.testing.assert_allclose(d, site.marker_radius, atol=1e-9)
    assert len(site.marker_centres) == len(theatre.MARKER_CENTRES) >= 4


def test_finer_cell_keeps_the_shape(site):
    fine = build_theatre(cell=0.25)
    assert fine.n_triangles > site.n_triangles
    np.testing.assert_allclose(fine.positions.min(0), site.positions.min(0))
    np.testing.assert_allclose(fine.positions.max(0), site.positions.max(0))


def test_deterministic():
    a, b = build_theatre(), build_theatre()
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.triangles, b.triangles)


@pytest.mark.parametrize("cell", [0.0, -1.0, 10.0])
def test_bad_cell_size_is_rejected(cell):
    with pytest.raises(ValueError, match="cell size"):
        build_theatre(cell)


def _slab_faces(site, z, up):
    """Plan corners (k, 3, 2) of the wall-material triangles flat at height ``z`` facing up/down."""
    corners = site.positions[site.triangles]
    normal_z = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])[:, 2]
    flat = np.all(np.abs(corners[:, :, 2] - z) < 1e-9, axis=1)
    keep = flat & (site.material_ids == MATERIAL_INDEX["wall"]) & ((normal_z > 0) == up)
    return corners[keep][:, :, :2]


def _covers(plan, point):
    """Whether any of the plan triangles (k, 3, 2) holds ``point`` (2,) (edges included)."""
    a, b, c = plan[:, 0] - point, plan[:, 1] - point, plan[:, 2] - point
    cross = lambda p, q: p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    s = np.stack([cross(a, b), cross(b, c), cross(c, a)], 1)
    return bool(np.any(np.all(s >= -1e-12, 1) | np.all(s <= 1e-12, 1)))


@pytest.mark.parametrize("tier", [0, 1])
def test_balcony_slab_reaches_the_rear_corners(site, tier):
    # The slab runs radially from the horseshoe front to the wall rectangle; the rear corners of
    # the room must be inside it (they were once cut off by a quad from the side wall straight
    # to the rear wall, leaving a 71 mm-inradius hole the demo's max error landed in).
    z = theatre.BALCONY_HEIGHTS[tier]
    half_width, depth = theatre.BALCONY_FRONT[tier]
    for faces in (_slab_faces(site, z, True), _slab_faces(site, z - theatre.BALCONY_SLAB, False)):
        for sx in (-1.0, 1.0):
            assert _covers(faces, np.array([sx * (theatre.HALF_WIDTH - 0.02), theatre.DEPTH - 0.02]))
        # Plan area: exactly the region between the front polyline and the walls.
        n = theatre._cells(2 * (theatre.BALCONY_ELLIPSE_Y - theatre.BALCONY_START_Y)
                           + np.pi * (half_width + depth) / 2, 0.25) + 1
        front, _ = theatre._balcony_front(half_width, depth, n)
        w, d, y0 = theatre.HALF_WIDTH, theatre.DEPTH, theatre.BALCONY_START_Y
        ring = np.concatenate([front, [[w, y0], [w, d], [-w, d], [-w, y0]]])
        expected = 0.5 * abs(np.dot(ring[:, 0], np.roll(ring[:, 1], -1))
                             - np.dot(ring[:, 1], np.roll(ring[:, 0], -1)))
        e1, e2 = faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
        assert area == pytest.approx(expected, rel=1e-9)
