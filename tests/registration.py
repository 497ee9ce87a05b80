"""Registration test scenes and measures shared by the tests and the benchmark (one home for each).

* :func:`random_pose`, :func:`perturbation`, :func:`moved_station` and :func:`perturb_stations`
  move stations away from where they really are (the scenes of issue 15);
* :func:`room_points`, :func:`sphere_cap`, :func:`station`, :func:`scan_set_of` and the constants
  ``RADIUS``, ``MARKERS``, ``ORIGINS`` build a small synthetic room with sphere targets (known
  truth) for ``tests/core/test_register.py`` and ``tests/blender/test_register_op.py``;
* :func:`overlap_nn` is the bunny goal's measure, "the median nearest-neighbour distance between
  overlapping scans", defined in its docstring.

Points are ``(n, 3) float64`` in the scan set's common frame, poses ``(4, 4) float64``.
"""

import math

import numpy as np

from addon.core import register, rotation, spatial_grid
from addon.core.scanset import Scan, ScanSet, transform_points

RADIUS = 0.1


def random_pose(rng, max_shift, max_degrees, centre=(0.0, 0.0, 0.0)):
    """A rigid motion turning by half to all of ``max_degrees`` about a random axis through
    ``centre`` and shifting by half to all of ``max_shift`` (metres) in a random direction."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    turn = rotation.rotation_vector_to_matrix(axis * math.radians(rng.uniform(0.5, 1.0) * max_degrees))
    shift = rng.normal(size=3)
    shift *= rng.uniform(0.5, 1.0) * max_shift / np.linalg.norm(shift)
    c = np.asarray(centre, np.float64)
    return register.make_pose(turn, c + shift - turn @ c)


def perturbation(rng, shift, yaw_deg, tilt_deg, centre):
    """Turn by ``yaw_deg`` about z and tilt by ``tilt_deg`` about a random horizontal axis, both
    about ``centre``; then shift by ``shift`` metres in a random direction (a levelled
    terrestrial station put in the wrong place)."""
    yaw = rotation.rotation_vector_to_matrix([0.0, 0.0, math.radians(yaw_deg)])
    a = rng.uniform(0, 2 * math.pi)
    tilt = rotation.rotation_vector_to_matrix(np.array([math.cos(a), math.sin(a), 0.0]) * math.radians(tilt_deg))
    turn = tilt @ yaw
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    c = np.asarray(centre, np.float64)
    return register.make_pose(turn, c + shift * direction - turn @ c)


def moved_station(scan_set, k, delta):
    """Copy of ``scan_set`` with station k shown at ``delta`` applied to where it is (points,
    pose and origin moved together; normals dropped, as they no longer fit)."""
    positions = scan_set.positions.copy()
    scans = list(scan_set.scans)
    sc = scans[k]
    positions[sc.slice] = transform_points(delta, positions[sc.slice])
    scans[k] = Scan(sc.name, delta @ sc.pose, transform_points(delta, sc.origin[None])[0], sc.start, sc.stop,
                    sc.grid_shape, sc.grid_index)
    return ScanSet(positions, scan_set.colors, scan_set.intensity, None, scans, scan_set.source,
                   dict(scan_set.metadata))


def perturb_stations(scan_set, rng, max_shift, max_degrees):
    """Every station but the first moved by :func:`random_pose` about its own centroid (the
    bunny goal: up to 5 mm and 3 degrees)."""
    for k in range(1, len(scan_set.scans)):
        centre = scan_set.positions[scan_set.scans[k].slice].mean(0)
        scan_set = moved_station(scan_set, k, random_pose(rng, max_shift, max_degrees, centre))
    return scan_set


# ---------------------------------------------------------------------------------------------
# The bunny goal's measure


def overlap_nn(scan_set, reach=0.001, max_angle=45.0, min_share=0.1, view_axes=None, k=16):
    """Median nearest-neighbour distance between overlapping scans, the bunny goal's measure.

    For every ordered pair of scans (a, b), each point of a looks for its nearest point of b.
    The pair of points counts when

    * the neighbour is within ``reach`` (default 1 mm, under two of the bunny scans' 0.56 x
      0.82 mm grid steps: farther partners are not the same surface but the rim of the overlap
      or a different part of the bunny, and measure where the scans end, not how well they
      agree), and
    * their normals (k-nearest-neighbour planes within 3 mm, each scan on its own) differ by at
      most ``max_angle`` degrees. With ``view_axes`` (one (3,) unit vector per scan, the common
      frame direction from the surface towards that scan's sensor) normals are oriented and the
      two sides of a thin part (an ear's front and back) disagree; without, the test is on
      ``|n_a . n_b|``.

    A pair of scans overlaps when at least ``min_share`` of a's points count. Its value is the
    median distance of its counted points.

    Returns
    -------
    (p,) float64
        One median per overlapping ordered pair (metres); callers report the median of these
        and their range. Two surfaces that agree perfectly still give about a third of the
        sampling step (the distance to the nearest sample of an independent sampling), about
        0.25 mm for the bunny: the floor of this measure.
    """
    cos_limit = math.cos(math.radians(max_angle))
    data = []
    for m, sc in enumerate(scan_set.scans):
        points = scan_set.positions[sc.slice]
        index = spatial_grid.build_point_index(points, max(reach, 0.003))
        normals, _ = spatial_grid.estimate_normals(index, k=k, radius=0.003)
        if view_axes is not None:
            flip = normals @ np.asarray(view_axes[m], np.float64) < 0
            normals[flip] *= -1.0
        data.append((points, index, normals))
    medians = []
    for i, (points, _, normals_a) in enumerate(data):
        for j, (_, index_b, normals_b) in enumerate(data):
            if i == j:
                continue
            nearest, d = spatial_grid.nearest_points(index_b, points, reach)
            found = nearest >= 0
            dot = np.einsum("ij,ij->i", normals_a[found], normals_b[nearest[found]])
            agree = (dot if view_axes is not None else np.abs(dot)) >= cos_limit
            counted = d[found][agree]
            if len(counted) >= min_share * len(points):
                medians.append(float(np.median(counted)))
    return np.array(medians)


def range_scan_view_axes(scan_set):
    """(s, 3) direction towards each Stanford range scan's sensor in the common frame: the
    Cyberware scans look down their local -z, so the sensor lies along local +z."""
    return np.array([np.asarray(sc.pose, np.float64)[:3, 2] for sc in scan_set.scans])


# ---------------------------------------------------------------------------------------------
# A synthetic room with sphere targets (known truth)


def room_points(rng, n):
    """(n, 3) points on a 10 x 8 x 4 m room with a pillar and a step (enough shape for ICP)."""
    faces = [  # (origin, u, v) rectangles
        ((0, 0, 0), (10, 0, 0), (0, 8, 0)), ((0, 0, 4), (10, 0, 0), (0, 8, 0)),
        ((0, 0, 0), (10, 0, 0), (0, 0, 4)), ((0, 8, 0), (10, 0, 0), (0, 0, 4)),
        ((0, 0, 0), (0, 8, 0), (0, 0, 4)), ((10, 0, 0), (0, 8, 0), (0, 0, 4)),
        ((6, 3, 0), (0.6, 0, 0), (0, 0, 4)), ((6, 3, 0), (0, 0.6, 0), (0, 0, 4)),
        ((1, 5, 0.5), (2, 0, 0), (0, 2, 0)), ((1, 5, 0), (2, 0, 0), (0, 0, 0.5)),
    ]
    area = np.array([np.linalg.norm(np.cross(u, v)) for _, u, v in faces])
    pick = rng.choice(len(faces), n, p=area / area.sum())
    o, u, v = (np.array([f[k] for f in faces], np.float64)[pick] for k in range(3))
    a, b = rng.random((2, n, 1))
    return o + a * u + b * v


def sphere_cap(rng, centre, radius, viewpoint, n):
    """(n, 3) points on the half of a sphere that faces ``viewpoint``."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    towards = viewpoint - centre
    d[d @ towards < 0] *= -1
    return centre + radius * d


MARKERS = np.array([[1.0, 0.2, 1.0], [9.0, 0.3, 2.5], [9.8, 6.0, 1.5], [0.3, 7.0, 3.0],
                    [5.0, 7.8, 0.8], [3.0, 0.2, 3.2]]) + [[0, RADIUS, 0], [0, RADIUS, 0], [-RADIUS, 0, 0],
                                                          [RADIUS, 0, 0], [0, -RADIUS, 0], [0, RADIUS, 0]]

ORIGINS = [np.array([3.0, 3.0, 1.5]), np.array([7.5, 5.0, 1.6]), np.array([4.0, 6.0, 1.4])]


def station(rng, origin, file_error, markers=MARKERS, n_room=30_000, noise=0.0005, extra=None):
    """One station's points (common frame, noise-free truth), intensity and its file pose error."""
    parts = [room_points(rng, n_room)]
    bright = [np.zeros(n_room)]
    for c in markers:
        parts.append(sphere_cap(rng, c, RADIUS, origin, 300))
        bright.append(np.ones(300))
    if extra is not None:
        parts.append(extra)
        bright.append(np.ones(len(extra)))
    points = np.concatenate(parts)
    points += rng.normal(scale=noise, size=points.shape)
    intensity = np.where(np.concatenate(bright) > 0, 0.95, 0.3) + rng.normal(scale=0.01, size=len(points))
    return points, intensity.astype(np.float32), file_error


def scan_set_of(stations, origins):
    """A ScanSet whose station k is shown at file_error_k (a wrong pose) applied to the truth."""
    positions, intensity, scans, cursor = [], [], [], 0
    for k, ((points, bright, error), origin) in enumerate(zip(stations, origins)):
        positions.append(transform_points(error, points))
        intensity.append(bright)
        scans.append(Scan(f"s{k}", error.copy(), transform_points(error, np.asarray(origin, float)[None])[0],
                          cursor, cursor + len(points)))
        cursor += len(points)
    return ScanSet(np.concatenate(positions), None, np.concatenate(intensity), None, scans, "synthetic")
