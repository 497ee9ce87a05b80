"""Station registration: targets, label-free matching, rigid fit, ICP, pose graph, failure cases.

Known truth from a small synthetic room and from the simulated theatre; real data from the ten
Stanford bunny range scans with their published ``bun.conf`` poses.
"""

import json
import math

import numpy as np
import pytest

from addon.core import demo, register, rotation, spatial_grid
from addon.core.scanset import ScanSet, transform_points
from tests.registration import (MARKERS, ORIGINS, RADIUS, moved_station, overlap_nn, perturb_stations,
                                random_pose, range_scan_view_axes, room_points, scan_set_of, sphere_cap,
                                station)


@pytest.fixture(scope="module")
def room():
    rng = np.random.default_rng(5)
    errors = [np.eye(4), random_pose(rng, 2.0, 10.0, ORIGINS[1]), random_pose(rng, 1.0, 8.0, ORIGINS[2])]
    return scan_set_of([station(rng, o, e) for o, e in zip(ORIGINS, errors)], ORIGINS), errors


# ---------------------------------------------------------------------------------------------
# pieces


def test_nearest_points_match_brute_force():
    rng = np.random.default_rng(0)
    points = rng.random((3000, 3))
    queries = rng.random((500, 3)) * 1.2 - 0.1
    index = spatial_grid.build_point_index(points, 0.05)
    for reach in (0.02, 0.05, 0.2):       # within a cell, a cell, several cells
        nearest, distance = spatial_grid.nearest_points(index, queries, reach)
        d = np.linalg.norm(queries[:, None] - points[None], axis=2)
        expect = np.where(d.min(1) <= reach, d.argmin(1), -1)
        assert np.array_equal(nearest, expect)
        assert np.allclose(distance[expect >= 0], d.min(1)[expect >= 0])
        assert np.isinf(distance[expect < 0]).all()


def test_normals_of_a_sphere_point_outwards_from_the_centre():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    index = spatial_grid.build_point_index(d, 0.1)
    normals, curvature = spatial_grid.estimate_normals(index, k=16)
    assert np.percentile(np.abs(np.einsum("ij,ij->i", normals, d)), 5) > 0.99
    assert np.median(curvature) < 0.01
    normals, _ = spatial_grid.estimate_normals(index, k=16, viewpoints=np.zeros((1, 3)),
                                               point_view=np.zeros(len(d), np.int64))
    assert (np.einsum("ij,ij->i", normals, d) < 0).all()          # turned towards the viewpoint


def test_normals_on_a_crowded_grid_match_brute_force_nearest_neighbours():
    # An index built for a wide radius on a dense cloud (hundreds of points a cell): the
    # normals come from a finer grid searched ring by ring, and must be those of the k
    # nearest neighbours exactly.
    rng = np.random.default_rng(13)
    xy = rng.random((20_000, 2))
    points = np.c_[xy, 0.05 * np.sin(6 * xy[:, 0]) * np.cos(4 * xy[:, 1])]
    index = spatial_grid.build_point_index(points, 0.25)
    normals, curvature = spatial_grid.estimate_normals(index, k=12, radius=0.25)
    for p in rng.choice(len(points), 200, replace=False):
        near = points[np.argsort(np.sum((points - points[p]) ** 2, axis=1))[:12]]
        _, sv, vt = np.linalg.svd(near - near.mean(0))
        assert abs(vt[-1] @ normals[p]) > 0.9999
        # the surface variation depends on exactly which 12 points were fitted
        assert curvature[p] == pytest.approx(sv[-1] ** 2 / np.sum(sv ** 2), rel=1e-6, abs=1e-12)


def test_fit_rigid_recovers_a_pose_and_weights_downplay_a_bad_pair():
    rng = np.random.default_rng(2)
    pose = random_pose(rng, 3.0, 40.0)
    source = rng.random((6, 3)) * 10
    target = transform_points(pose, source)
    assert np.allclose(register.fit_rigid(source, target), pose, atol=1e-10)
    target[0] += 0.05                                       # one bad target
    weights = np.r_[1e-6, np.ones(5)]
    dt, dr = register.pose_difference(pose, register.fit_rigid(source, target, weights))
    assert dt < 1e-5 and dr < 1e-5
    dt, _ = register.pose_difference(pose, register.fit_rigid(source, target))
    assert dt > 1e-3                                        # unweighted, it shows
    with pytest.raises(ValueError, match="at least 3"):
        register.fit_rigid(source[:2], target[:2])


def test_match_markers_without_labels_survives_a_missing_and_a_spurious_target():
    rng = np.random.default_rng(3)
    pose = random_pose(rng, 2.0, 30.0)
    a = MARKERS
    keep = [4, 0, 2, 5, 1]                                  # target 3 unseen, order shuffled
    b = transform_points(register.invert_pose(pose), a[keep]) + rng.normal(scale=0.001, size=(5, 3))
    b = np.vstack([b[:2], [[2.0, 2.0, 2.0]], b[2:]])        # a spurious bright object
    pairs = register.match_markers(a, b, 0.01)
    expect = sorted((keep[k], k if k < 2 else k + 1) for k in range(5))
    assert [tuple(p) for p in pairs] == expect


def test_find_markers_fits_centres_with_an_honest_uncertainty_and_rejects_flat_patches():
    rng = np.random.default_rng(4)
    viewpoint = np.array([0.0, 0.0, 0.0])
    centres = np.array([[5.0, 0.0, 0.0], [0.0, 6.0, 1.0]])
    noise = 0.002
    caps = [sphere_cap(rng, c, RADIUS, viewpoint, 400) for c in centres]
    flat = np.c_[rng.random((400, 2)) * 0.2, np.full(400, 3.0)] + [-3.0, -3.0, 0.0]   # a bright sign
    points = np.concatenate(caps + [flat]) + rng.normal(scale=noise, size=(1200, 3))
    intensity = np.full(len(points), 0.95)
    markers = register.find_markers(points, intensity, RADIUS, viewpoint=viewpoint)
    assert len(markers) == 2
    assert len(markers.rejected) == 1 and "-2.9" in markers.rejected[0]      # the sign, named by place
    order = np.argsort(markers.centres[:, 1])
    errors = np.linalg.norm(markers.centres[order] - centres, axis=1)
    assert errors.max() < 0.001                             # sub-millimetre from 2 mm noise
    # The stated sigma is the right size: the error is within 4 sigma and sigma well under 1 mm.
    assert (errors < 4 * markers.sigmas[order]).all() and markers.sigmas.max() < 0.0005


def test_icp_point_to_plane_recovers_a_small_motion():
    rng = np.random.default_rng(6)
    truth = room_points(rng, 60_000)
    target = truth[:30_000]
    source_true = truth[30_000:]
    motion = random_pose(rng, 0.03, 1.0, truth.mean(0))
    source = transform_points(register.invert_pose(motion), source_true)
    index = spatial_grid.build_point_index(target, 0.2)
    normals, _ = spatial_grid.estimate_normals(index, k=12)
    result = register.icp_point_to_plane(source, index, normals, max_distance=0.1, iterations=40)
    dt, dr = register.pose_difference(motion, result.pose)
    assert dt < 2e-4 and dr < 0.005
    assert result.rms_after < result.rms_before
    assert result.overlap_after > 0.95


def test_pose_graph_spreads_a_loop_error_instead_of_piling_it_up():
    rng = np.random.default_rng(7)
    truth = [np.eye(4)] + [random_pose(rng, 5.0, 30.0) for _ in range(3)]
    edges = []
    for i, j in [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)]:
        t = register.invert_pose(truth[i]) @ truth[j]
        noise = random_pose(rng, 0.002, 0.02)
        edges.append((i, j, noise @ t, np.eye(6)))
    chain = [np.eye(4)]
    for i, j, t, _ in edges[:3]:
        chain.append(chain[i] @ t)
    adjusted, residuals = register.adjust_pose_graph(chain, edges, fixed=0)
    chain_error = max(register.pose_difference(a, b)[0] for a, b in zip(truth, chain))
    graph_error = max(register.pose_difference(a, b)[0] for a, b in zip(truth, adjusted))
    assert graph_error < chain_error
    assert np.allclose(adjusted[0], np.eye(4))
    assert len(residuals) == 5


# ---------------------------------------------------------------------------------------------
# whole stations, known truth


def test_markers_then_icp_place_three_stations_of_a_room(room):
    scan_set, errors = room
    registered, report = register.register_stations(scan_set, "markers+icp", marker_radius=RADIUS)
    for k in (1, 2):
        # station k was shown at errors[k] @ truth; registered must undo it: pose_after = pose_true (I)
        dt, dr = register.pose_difference(np.eye(4), registered.scans[k].pose)
        assert dt < 0.0005 and dr < 0.005, (k, dt, dr)
        assert report.stations[k].start == "markers"
    assert [p.kind for p in report.pairs].count("markers") == 3
    assert [p.kind for p in report.pairs].count("icp") == 3
    text = report.format()
    assert "target" in text and "icp s0 <- s1" in text
    assert registered.metadata["registration"]["method"] == "markers+icp"
    # points moved with their stations; the input is untouched
    s = registered.scans[1].slice
    assert np.allclose(registered.positions[s], transform_points(register.invert_pose(errors[1]),
                                                                 scan_set.positions[s]), atol=1e-3)
    assert np.allclose(scan_set.scans[1].pose, errors[1])


def test_markers_alone_and_the_json_report(room):
    scan_set, _ = room
    registered, report = register.register_stations(scan_set, "markers", marker_radius=RADIUS)
    for k in (1, 2):
        dt, dr = register.pose_difference(np.eye(4), registered.scans[k].pose)
        assert dt < 0.002 and dr < 0.02
    data = json.loads(report.to_json())
    assert [s["name"] for s in data["stations"]] == ["s0", "s1", "s2"]
    errors = [e[3] for c in data["constraints"] for e in c["marker_errors_mm"]]
    assert len(errors) == 3 * 6 and max(errors) < 3.0
    assert data["stations"][1]["n_markers"] == 6


@pytest.mark.parametrize("n_targets, start", [(2, "two targets + level"), (1, "coarse search")])
def test_fewer_than_three_targets_start_from_the_level_or_a_coarse_search(n_targets, start):
    # Levelled stations (a yaw and a shift apart): two shared targets fix them, as in Cyclone;
    # one target does not, and the coarse search takes over. Both are reported as such.
    rng = np.random.default_rng(8)
    error = register.make_pose(rotation.rotation_vector_to_matrix([0, 0, math.radians(35)]), [1.5, -2.0, 0.0])
    few = MARKERS[:n_targets]
    stations = [station(rng, ORIGINS[0], np.eye(4), few), station(rng, ORIGINS[1], error, few)]
    scan_set = scan_set_of(stations, ORIGINS[:2])
    with pytest.raises(ValueError, match=rf"share {n_targets if n_targets > 1 else 0} matching target\(s\), need 3"):
        register.register_stations(scan_set, "markers", marker_radius=RADIUS)
    registered, report = register.register_stations(scan_set, "markers+icp", marker_radius=RADIUS)
    dt, dr = register.pose_difference(np.eye(4), registered.scans[1].pose)
    assert dt < 0.001 and dr < 0.01
    assert report.stations[1].start == start
    assert any(("level" if n_targets == 2 else "coarse") in n for n in report.notes)


def test_fit_level_recovers_a_yaw_and_shift_from_two_points():
    rng = np.random.default_rng(12)
    pose = register.make_pose(rotation.rotation_vector_to_matrix([0, 0, math.radians(-140)]), [3.0, -1.0, 0.4])
    source = rng.random((2, 3)) * 10
    assert np.allclose(register.fit_level(source, transform_points(pose, source)), pose, atol=1e-10)
    with pytest.raises(ValueError, match="vertical line"):
        register.fit_level([[1.0, 2.0, 0.0], [1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]])


# ---------------------------------------------------------------------------------------------
# bad input: clear messages, poses left as they were


def test_no_targets_in_one_station(room):
    scan_set, _ = room
    dim = ScanSet(scan_set.positions, None, scan_set.intensity.copy(), None, scan_set.scans, "dim")
    dim.intensity[dim.scans[2].slice] = 0.3
    before = [s.pose.copy() for s in dim.scans]
    with pytest.raises(ValueError, match=r"s2.*(no targets found in s2|s2: 0 targets)"):
        register.register_stations(dim, "markers", marker_radius=RADIUS)
    assert all(np.array_equal(a, s.pose) for a, s in zip(before, dim.scans))


def test_targets_on_one_line_are_refused():
    rng = np.random.default_rng(9)
    line = np.array([[1.0, 0.2, 1.0], [4.0, 0.2, 1.0], [8.0, 0.2, 1.0]]) + [0, RADIUS, 0]
    error = random_pose(rng, 0.5, 5.0, ORIGINS[1])
    scan_set = scan_set_of([station(rng, ORIGINS[0], np.eye(4), line), station(rng, ORIGINS[1], error, line)],
                           ORIGINS[:2])
    with pytest.raises(ValueError, match="one line"):
        register.register_stations(scan_set, "markers", marker_radius=RADIUS)


def test_stations_that_do_not_overlap():
    rng = np.random.default_rng(10)
    a = station(rng, ORIGINS[0], np.eye(4), MARKERS[:0], n_room=5000)
    # b: a sphere 100 m away, its file pose right (it simply is elsewhere)
    d = rng.normal(size=(5000, 3))
    b_points = [100.0, 0.0, 0.0] + 3.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    b = (b_points, np.full(5000, 0.3, np.float32), np.eye(4))
    scan_set = scan_set_of([a, b], [ORIGINS[0], [100.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"do not overlap.*s1 \(best: 0\.0% of its points within"):
        register.register_stations(scan_set, "icp", initial_error=0.5)


def test_bad_arguments(room):
    scan_set, _ = room
    with pytest.raises(ValueError, match="method"):
        register.register_stations(scan_set, "magic")
    one = scan_set.subset(np.r_[np.ones(scan_set.scans[0].n_points, bool),
                                np.zeros(scan_set.n_points - scan_set.scans[0].n_points, bool)])
    one.scans = one.scans[:1]
    with pytest.raises(ValueError, match="at least two stations"):
        register.register_stations(one)
    no_intensity = ScanSet(scan_set.positions, None, None, None, scan_set.scans, "x")
    with pytest.raises(ValueError, match="no intensity"):
        register.register_stations(no_intensity, "markers")


# ---------------------------------------------------------------------------------------------
# the simulated theatre and the real bunny


@pytest.fixture(scope="module")
def theatre():
    # A band of elevations at the default step keeps this small (about 300 k points).
    return demo.simulate_demo(300_000, elevation_range=(-20.0, 30.0))


def test_theatre_station_perturbed_by_metres_is_recovered(theatre):
    s = theatre.scan_set
    delta = register.make_pose(rotation.rotation_vector_to_matrix([math.radians(2.0), 0, 0])
                               @ rotation.rotation_vector_to_matrix([0, 0, math.radians(10.0)]), [1.2, -1.5, 0.3])
    moved = moved_station(s, 1, delta)
    registered, report = register.register_stations(moved, "markers+icp")
    dt, dr = register.pose_difference(s.scans[1].pose, registered.scans[1].pose)
    assert report.stations[0].n_markers == report.stations[1].n_markers == 6
    assert dt < 0.005 and dr < 0.02, (dt, dr)


def test_bunny_range_scans_perturbed_are_registered_as_well_as_published(shared_data):
    # Four of the ten scans (a ring of views 45 degrees apart, so the pose graph has a loop) and
    # 15 k ICP points per scan keep this small; tests/bench/bench_register.py runs all ten.
    from addon.formats.ply import read_conf

    everything = read_conf(shared_data / "stanford-bunny-range" / "bun.conf")
    names = ("bun000", "bun045", "bun090", "bun315")
    keep = np.zeros(everything.n_points, bool)
    for sc in everything.scans:
        keep[sc.slice] = sc.name in names
    published = everything.subset(keep)
    published.scans = [s for s in published.scans if s.n_points]
    perturbed = perturb_stations(published, np.random.default_rng(11), 0.005, 3.0)
    registered, report = register.register_stations(perturbed, "icp", initial_error=0.01, max_icp_points=15_000)
    axes = range_scan_view_axes(published)        # the measure's normals face each scan's sensor
    ours = overlap_nn(registered, view_axes=range_scan_view_axes(registered))
    theirs = overlap_nn(published, view_axes=axes)
    assert np.median(overlap_nn(perturbed, reach=0.002)) > 1.5 * np.median(theirs)  # the perturbation shows
    assert np.median(ours) <= np.median(theirs) * 1.02
    assert len(ours) >= len(theirs)
    assert sum(p.kind == "icp" for p in report.pairs) >= 4                      # a loop, not a chain


def test_fits_refuse_weights_that_give_no_pose():
    from addon.core.register.rigid import fit_level, fit_rigid

    src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    for fit in (fit_rigid, fit_level):
        for weights in ([0, 0, 0, 0], [1, -1, 1, 1], [1, np.nan, 1, 1], [1, 1, 1]):
            with pytest.raises(ValueError, match="weights"):
                fit(src, src + 0.5, weights)
