"""The demo site in memory: two stations that see every marker, free air, scoring against the truth."""

import numpy as np
import pytest

from addon.core import demo
from addon.core.register import find_markers


def test_default_demo_sees_every_marker_from_both_stations():
    sim = demo.simulate_demo(300_000, elevation_range=(-20.0, 30.0))   # the default step, a band
    for scan in sim.scan_set.scans:
        s = scan.slice
        centres = find_markers(sim.scan_set.positions[s], sim.scan_set.intensity[s], demo.MARKER_RADIUS).centres
        distance = np.linalg.norm(centres[:, None] - demo.MARKER_CENTRES[None], axis=2)
        assert len(centres) == len(demo.MARKER_CENTRES)
        assert distance.min(1).max() < 0.05


def test_documented_free_air_is_clear_of_the_theatre():
    """The camera-path regions promised in addon.core.theatre's docstring hold no geometry."""
    rng = np.random.default_rng(0)
    aisle = np.c_[rng.uniform(-0.6, 0.6, 3000), rng.uniform(9.0, 24.0, 3000), rng.uniform(0.3, 3.5, 3000)]
    above = np.c_[rng.uniform(-5.5, 5.5, 3000), rng.uniform(9.0, 18.5, 3000), rng.uniform(1.2, 8.8, 3000)]
    site = demo.ground_truth()
    for points in (aisle, above):
        assert demo.clearance(points, site).min() > 0.05
    # And the stations themselves stand in free air.
    origins = np.array([s.origin for s in demo.DEFAULT_STATIONS])
    assert demo.clearance(origins, site).min() > 0.5


def test_score_mesh_of_the_truth_and_of_a_shifted_copy():
    site = demo.ground_truth()
    assert demo.score_mesh(site.positions, site.triangles, site=site).max_mm < 1e-6
    # Offsets are added back: a copy stored 5 m off with its offset scores exactly zero too.
    shifted = site.positions - [5.0, 0.0, 0.0]
    assert demo.score_mesh(shifted, site.triangles, offset=(5.0, 0.0, 0.0), site=site).max_mm < 1e-6
    # Raising everything 10 mm: horizontal surfaces are 10 mm off, walls 0, nothing more than 10.
    report = demo.score_mesh(site.positions + [0, 0, 0.01], site.triangles, site=site)
    assert 1.0 < report.mean_mm < 10.0 and report.max_mm <= 10.0 + 1e-6


def test_too_few_points_is_rejected():
    with pytest.raises(ValueError, match="at least"):
        demo.demo_settings(3)


def test_dense_max_finds_a_chamfer_that_the_random_samples_miss():
    """Two triangles cut a concave corner (floor z = 0, wall x = 0): their corners lie on the
    truth and their worst point, 0.5 m off, is a whole diagonal inside them."""
    from addon.core.spatial_grid import build_grid

    truth = np.array([[0, -2, 0], [3, -2, 0], [3, 3, 0], [0, 3, 0],
                      [0, -2, 0], [0, 3, 0], [0, 3, 3], [0, -2, 3]], float)
    grid = build_grid(truth, np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]))
    chamfer = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 1], [1, 1, 0]], float)
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    dense = demo.dense_max_error(chamfer, tris, grid=grid)
    assert dense.max_m == pytest.approx(0.5, abs=1e-9)
    # the bound is an upper bound, and close: within the finest probe spacing
    assert dense.max_m <= dense.bound_m <= 0.5 + np.sqrt(3) / 16 + 1e-9     # longest edge / 16
    assert dense.probed.all() and dense.errors == pytest.approx([0.5, 0.5], abs=1e-9)
    # the same mesh, the same answer (no sampling involved)
    assert demo.dense_max_error(chamfer, tris, grid=grid).max_m == dense.max_m
    # corners and a few random samples see much less than the ridge
    corners = demo.dense_max_error(chamfer, tris, grid=grid, order=1, refine=1)
    assert corners.max_m < 1e-9 and corners.bound_m >= 0.5


def test_dense_max_of_the_truth_and_of_a_raised_copy():
    from addon.core.spatial_grid import build_grid

    site = demo.ground_truth()
    grid = build_grid(site.positions, site.triangles)
    some = site.triangles[::20]        # every triangle of the truth is probed (all are exact)
    assert demo.dense_max_error(site.positions, some, grid=grid).max_m < 1e-9
    report = demo.score_mesh(site.positions + [0, 0, 0.01], some, site=site, grid=grid, dense_max=True)
    assert report.max_mm == pytest.approx(10.0, abs=1e-6)
    with pytest.raises(ValueError, match="index outside"):
        demo.dense_max_error(site.positions[:3], site.triangles, grid=grid)
