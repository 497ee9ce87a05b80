"""The terrestrial laser scanner simulator: ray casting, noise, dropouts, markers, PTX round trip."""

import math

import numpy as np
import pytest

from addon.core.register import find_markers
from addon.core.scanner import (ScannerSettings, Station, cast_rays, simulate_scans,
                                step_for_points)
from addon.core.spatial_grid import build_grid
from addon.core.theatre import MATERIAL_INDEX, build_theatre

STATIONS = [Station("front", (-0.3, 10.5, 1.6), 12.0), Station("rear", (0.4, 20.0, 1.6), -7.0)]


@pytest.fixture(scope="module")
def site():
    return build_theatre()


@pytest.fixture(scope="module")
def grid(site):
    return build_grid(site.positions, site.triangles)


def scan(site, grid, stations=STATIONS, seed=0, **settings):
    settings.setdefault("step", 2.0)
    return simulate_scans(site.positions, site.triangles, site.reflectivity(), site.colors(),
                          stations, ScannerSettings(**settings), seed=seed, grid=grid)


def brute_force_hits(origin, directions, positions, triangles):
    """Nearest two-sided ray/triangle hit by testing every triangle (numpy, for reference)."""
    v0 = positions[triangles[:, 0]]
    e1 = positions[triangles[:, 1]] - v0
    e2 = positions[triangles[:, 2]] - v0
    best_t = np.full(len(directions), np.inf)
    best_tri = np.full(len(directions), -1)
    for i, d in enumerate(directions):
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = origin - v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        if hit.any():
            k = np.flatnonzero(hit)[np.argmin(t[hit])]
            best_t[i], best_tri[i] = t[k], k
    return best_t, best_tri


def test_grid_ray_cast_matches_brute_force():
    coarse = build_theatre(cell=2.0)
    grid = build_grid(coarse.positions, coarse.triangles)
    origin = np.array([0.7, 14.0, 1.6])
    azimuths = np.radians(np.arange(0.0, 360.0, 9.1))
    elevations = np.radians(np.arange(-48.0, 90.0, 11.3))
    t, tri = cast_rays(grid, origin, np.eye(3), azimuths, elevations)
    az = np.repeat(azimuths, len(elevations))              # column-major, like cast_rays
    el = np.tile(elevations, len(azimuths))
    directions = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    ref_t, ref_tri = brute_force_hits(origin, directions, coarse.positions, coarse.triangles)
    assert np.isfinite(ref_t).all()                         # the room is closed
    np.testing.assert_allclose(t, ref_t, rtol=0, atol=1e-9)


def test_rays_that_miss_everything_report_no_hit():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    grid = build_grid(positions, np.array([[0, 1, 2]]))
    t, tri = cast_rays(grid, np.array([0.2, 0.2, 1.0]), np.eye(3), np.radians([0.0, 90.0]),
                       np.radians([-90.0, -45.0, 0.0, 45.0]))
    k_down = 0 * 4 + 0                                       # column 0, row 0 (straight down)
    assert tri[k_down] == 0 and t[k_down] == pytest.approx(1.0)
    assert (tri[1:4] == -1).all() and np.isinf(t[1:4]).all()


def test_scan_structure_poses_and_grid(site, grid):
    sim = scan(site, grid)
    ss = sim.scan_set
    ss.validate()
    assert [s.name for s in ss.scans] == ["front", "rear"]
    for station, s in zip(STATIONS, ss.scans):
        np.testing.assert_allclose(s.origin, station.origin)
        np.testing.assert_allclose(s.pose[:3, 3], station.origin)
        yaw = math.degrees(math.atan2(s.pose[1, 0], s.pose[0, 0]))
        assert yaw == pytest.approx(station.yaw)
        rows, cols = s.grid_shape
        assert cols == 180 and rows == 71                    # 360 / 2 and -50..90 by 2
        assert len(np.unique(s.grid_index)) == s.n_points
        assert s.grid_index.min() >= 0 and s.grid_index.max() < rows * cols
        assert 0.9 * rows * cols < s.n_points <= rows * cols    # closed room: nearly all return
        ranges = np.linalg.norm(ss.positions[s.slice] - s.origin, axis=1)
        assert ranges.min() > 1.0 - 0.05 and ranges.max() < 30.0
    assert ss.colors.dtype == np.uint8 and ss.intensity.dtype == np.float32
    assert 0.0 <= ss.intensity.min() and ss.intensity.max() <= 1.0


def test_points_follow_the_station_grid_directions(site, grid):
    """Each point lies along the direction of its grid cell, in the station's turned frame."""
    settings = ScannerSettings(step=2.0, sigma_0=0.0, sigma_25=0.0)
    sim = scan(site, grid, sigma_0=0.0, sigma_25=0.0)
    azimuths, elevations = settings.grid()
    for s in sim.scan_set.scans:
        row, col = np.divmod(s.grid_index, s.grid_shape[1])
        local = (sim.scan_set.positions[s.slice] - s.origin) @ s.pose[:3, :3]
        local /= np.linalg.norm(local, axis=1, keepdims=True)
        np.testing.assert_allclose(np.arcsin(np.clip(local[:, 2], -1, 1)), elevations[row], atol=1e-9)
        flat = np.cos(elevations[row]) > 1e-6
        az = np.arctan2(local[flat, 1], local[flat, 0]) % (2 * np.pi)
        np.testing.assert_allclose(np.angle(np.exp(1j * (az - azimuths[col[flat]]))), 0.0, atol=1e-9)
    np.testing.assert_allclose(sim.scan_set.positions, sim.true_positions, atol=1e-12)


def test_most_hits_see_the_front_of_the_surface(site, grid):
    """Triangle winding faces the scanner: normals point into the room and out of solids."""
    sim = scan(site, grid)
    s = sim.scan_set
    e1 = site.positions[site.triangles[:, 1]] - site.positions[site.triangles[:, 0]]
    e2 = site.positions[site.triangles[:, 2]] - site.positions[site.triangles[:, 0]]
    normals = np.cross(e1, e2)[sim.triangle_ids]
    origins = np.repeat([sc.origin for sc in s.scans], [sc.n_points for sc in s.scans], axis=0)
    facing = np.einsum("ij,ij->i", normals, sim.true_positions - origins) < 0
    assert facing.mean() > 0.995


@pytest.mark.parametrize("sigma_0, sigma_25", [(0.02, 0.02), (0.002, 0.020)])
def test_range_noise_matches_the_requested_sigma(site, grid, sigma_0, sigma_25):
    sim = scan(site, grid, step=1.0, sigma_0=sigma_0, sigma_25=sigma_25, seed=5)
    s = sim.scan_set
    origins = np.repeat([sc.origin for sc in s.scans], [sc.n_points for sc in s.scans], axis=0)
    true_r = np.linalg.norm(sim.true_positions - origins, axis=1)
    residual = np.linalg.norm(s.positions - origins, axis=1) - true_r
    sigma = sim.settings.sigma(true_r)
    z = residual / sigma
    assert len(z) > 40_000
    assert abs(z.mean()) < 0.02
    assert z.std() == pytest.approx(1.0, abs=0.02)
    # The default model is 20 mm at 25 m.
    assert ScannerSettings().sigma(25.0) == pytest.approx(0.020)


def test_dropouts_happen_on_dark_surfaces(site, grid):
    kept = scan(site, grid, step=1.0, seed=1)
    all_hits = scan(site, grid, step=1.0, seed=1, dropout_signal=1e-9)
    def count(sim, name):
        return np.count_nonzero(site.material_ids[sim.triangle_ids] == MATERIAL_INDEX[name])
    seat_loss = 1 - count(kept, "seat") / count(all_hits, "seat")
    wall_loss = 1 - count(kept, "wall") / count(all_hits, "wall")
    assert seat_loss > 0.15
    assert wall_loss < 0.002
    # Lost returns are holes in the grid, not moved points.
    assert kept.scan_set.n_points < all_hits.scan_set.n_points


def test_range_limits(site, grid):
    sim = scan(site, grid, min_range=3.0, max_range=12.0, sigma_0=0.0, sigma_25=0.0)
    for s in sim.scan_set.scans:
        r = np.linalg.norm(sim.scan_set.positions[s.slice] - s.origin, axis=1)
        assert r.min() >= 3.0 and r.max() <= 12.0


def test_same_seed_same_scan_other_seed_other_noise(site, grid):
    a, b, c = (scan(site, grid, seed=seed) for seed in (3, 3, 4))
    np.testing.assert_array_equal(a.scan_set.positions, b.scan_set.positions)
    np.testing.assert_array_equal(a.scan_set.colors, b.scan_set.colors)
    assert not np.array_equal(a.scan_set.positions[:1000], c.scan_set.positions[:1000])


def test_markers_are_found_in_both_scans(site, grid):
    # A band of elevations around the markers at a fine step keeps the test small.
    sim = scan(site, grid, step=0.4, elevation_range=(-20.0, 30.0), seed=2)
    s = sim.scan_set
    for sc in s.scans:
        found = find_markers(s.positions[sc.slice], s.intensity[sc.slice], site.marker_radius, viewpoint=sc.origin)
        centres, counts = found.centres, found.counts
        assert len(centres) == len(site.marker_centres), sc.name
        distance = np.linalg.norm(centres[:, None] - site.marker_centres[None], axis=2)
        assert sorted(distance.argmin(1)) == list(range(len(site.marker_centres)))
        assert distance.min(1).max() < 0.04                  # 2 x sigma at 25 m
        assert counts.min() >= 5


def test_find_markers_fits_an_exact_sphere_cap():
    rng = np.random.default_rng(0)
    centre, radius = np.array([1.0, -2.0, 3.0]), 0.2
    directions = rng.normal(size=(400, 3)) + [4.0, 0, 0]      # a cap facing +x
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    cap = centre + radius * directions[directions[:, 0] > 0.5]
    clutter = rng.uniform(-5, 5, size=(2000, 3))
    positions = np.concatenate([cap, clutter])
    intensity = np.concatenate([np.full(len(cap), 0.95), np.full(len(clutter), 0.5)])
    found = find_markers(positions, intensity, radius)
    centres, counts = found.centres, found.counts
    assert counts.tolist() == [len(cap)]
    np.testing.assert_allclose(centres[0], centre, atol=1e-8)


def test_step_for_points():
    step = step_for_points(150_000)
    azimuths, elevations = ScannerSettings(step=step).grid()
    assert len(azimuths) * len(elevations) == pytest.approx(150_000, rel=0.01)
    with pytest.raises(ValueError):
        step_for_points(1)


@pytest.mark.parametrize("kwargs, match", [
    ({"step": 0.0}, "angular step"),
    ({"azimuth_range": (10.0, 0.0)}, "azimuth range"),
    ({"elevation_range": (-95.0, 10.0)}, "elevation range"),
    ({"min_range": 5.0, "max_range": 2.0}, "range limits"),
    ({"sigma_25": -1.0}, "sigma"),
])
def test_bad_settings_are_rejected(site, grid, kwargs, match):
    with pytest.raises(ValueError, match=match):
        scan(site, grid, **kwargs)


def test_bad_inputs_are_rejected(site, grid):
    with pytest.raises(ValueError, match="at least one"):
        scan(site, grid, stations=[])
    with pytest.raises(ValueError, match="unique"):
        scan(site, grid, stations=[STATIONS[0], STATIONS[0]])
    with pytest.raises(ValueError, match="one reflectivity"):
        simulate_scans(site.positions, site.triangles, site.reflectivity()[:-1], site.colors(), STATIONS)
    with pytest.raises(ValueError, match="zero triangles"):
        build_grid(site.positions, np.empty((0, 3), int))


def test_station_poses_round_trip_through_the_ptx_reader(site, grid, tmp_path):
    from addon.formats import read
    from addon.formats.ptx import write_ptx

    sim = scan(site, grid, step=3.0, seed=9)
    path = tmp_path / "theatre.ptx"
    write_ptx(path, sim.scan_set)
    back = read(str(path))
    assert len(back.scans) == 2
    for a, b in zip(sim.scan_set.scans, back.scans):
        np.testing.assert_allclose(b.pose, a.pose, atol=1e-9)
        np.testing.assert_allclose(b.origin, a.origin, atol=1e-6)
        assert b.grid_shape == a.grid_shape
        np.testing.assert_array_equal(np.sort(b.grid_index), np.sort(a.grid_index))
        # Same points cell by cell (PTX keeps 6 decimals in the local frame).
        pa = sim.scan_set.positions[a.slice][np.argsort(a.grid_index)]
        pb = back.positions[b.slice][np.argsort(b.grid_index)]
        np.testing.assert_allclose(pb, pa, atol=2e-6)
        ca = sim.scan_set.colors[a.slice][np.argsort(a.grid_index)]
        np.testing.assert_array_equal(back.colors[b.slice][np.argsort(b.grid_index)], ca)


def test_bad_meshes_and_stations_are_rejected(site):
    refl, colors = site.reflectivity(), site.colors()
    bad = site.positions.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="scanned mesh"):
        simulate_scans(bad, site.triangles, refl, colors, STATIONS)
    with pytest.raises(ValueError, match="out of range"):
        simulate_scans(site.positions, site.triangles + len(site.positions), refl, colors, STATIONS)
    with pytest.raises(ValueError, match="origin"):
        simulate_scans(site.positions, site.triangles, refl, colors, [Station("x", (0.0, np.inf, 1.0))])


def test_progress_is_reported_up_to_completion(site, grid):
    calls = []
    simulate_scans(site.positions, site.triangles, site.reflectivity(), site.colors(), STATIONS,
                   ScannerSettings(step=0.5, elevation_range=(-10.0, 10.0)), grid=grid,
                   progress=lambda fraction, message: calls.append((fraction, message)))
    fractions = [f for f, _ in calls]
    assert len(calls) >= 2 and fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert "front" in calls[0][1] and "rear" in calls[-1][1]
