"""Turning Y-up (or X-up) scans to Blender's Z-up, and telling the up axis from a turntable."""

import numpy as np
import pytest

from addon.core.rotation import quaternion_to_matrix
from addon.core.scanset import Scan, ScanSet
from addon.core.up_axis import UP_AXES, resting_up_axis, rotate_up, turntable_up_axis, up_rotation


@pytest.mark.parametrize("axis", UP_AXES)
def test_each_up_axis_turns_to_z_by_a_proper_rotation(axis):
    rotation = up_rotation(axis)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    file_up = np.zeros(3)
    file_up["XYZ".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    np.testing.assert_allclose(rotation @ file_up, [0, 0, 1], atol=1e-12)


def _turned(axis_vector, degrees):
    half = np.radians(degrees) / 2
    q = np.r_[np.cos(half), np.sin(half) * np.asarray(axis_vector, float)]
    pose = np.eye(4)
    pose[:3, :3] = quaternion_to_matrix(q)
    return pose


def _scans(poses):
    return [Scan(f"s{k}", pose, pose[:3, 3].copy(), k, k + 1) for k, pose in enumerate(poses)]


def test_turntable_axis_from_the_stations_turns():
    # a turntable about Y (the Stanford scans), with two extra views about other axes
    poses = [np.eye(4)] + [_turned([0, 1, 0], a) for a in (45, 90, 180, 270)] + \
        [_turned([1, 0, 0], 60), _turned([0.1, 0.7, 0.7], 140)]
    assert turntable_up_axis(_scans(poses)) == "Y"
    # a levelled scanner moved round a site turns about Z
    assert turntable_up_axis(_scans([np.eye(4)] + [_turned([0, 0, 1], a) for a in (30, 100, 200)])) == "Z"
    # nothing to go on: one station, stations that did not turn, or turns about scattered axes
    assert turntable_up_axis(_scans([np.eye(4)])) == "Z"
    assert turntable_up_axis(_scans([np.eye(4)] * 4)) == "Z"
    assert turntable_up_axis(_scans([np.eye(4), _turned([1, 0, 0], 50), _turned([0, 1, 0], 50),
                                     _turned([0.6, 0, 0.8], 50)])) == "Z"


def test_rotate_up_turns_points_normals_and_poses_together():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(20, 3))
    normals = rng.normal(size=(20, 3)).astype(np.float32)
    pose = _turned([0, 1, 0], 30)
    pose[:3, 3] = [1, 2, 3]
    scan_set = ScanSet(points, None, None, normals, [Scan("a", pose, np.array([1.0, 2, 3]), 0, 20)],
                       "a.ply", {"format": "PLY"})
    turned = rotate_up(scan_set, "Y")
    np.testing.assert_allclose(turned.positions[:, 2], points[:, 1])       # file Y is now up
    np.testing.assert_allclose(turned.positions[:, 1], -points[:, 2])
    np.testing.assert_allclose(turned.normals[:, 2], normals[:, 1], rtol=1e-6)
    scan = turned.scans[0]
    np.testing.assert_allclose(scan.origin, [1, -3, 2])
    # the pose still maps the station's local points to the (turned) common frame
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    np.testing.assert_allclose(local @ scan.pose[:3, :3].T + scan.pose[:3, 3], turned.positions, atol=1e-12)
    assert turned.metadata["up_axis"] == "Y" and "up_axis" not in scan_set.metadata
    assert rotate_up(scan_set, "Z") is scan_set
    with pytest.raises(ValueError, match="up axis must be one of"):
        rotate_up(scan_set, "W")


def test_read_up_axis_option_on_the_real_bunny(shared_data):
    from addon.formats import read

    path = shared_data / "stanford-bunny-range" / "bun.conf"
    as_is = read(path)
    auto = read(path, up_axis="auto")
    assert auto.metadata["up_axis"] == "Y"
    np.testing.assert_allclose(auto.positions, read(path, up_axis="Y").positions)
    np.testing.assert_allclose(auto.positions[:, 2], as_is.positions[:, 1])
    # the bunny sits on its base: its ears are the top of the turned scan
    assert np.ptp(auto.positions[:, 2]) == pytest.approx(np.ptp(as_is.positions[:, 1]))
    # the crop box is in the turned frame
    low = auto.positions[:, 2].min()
    cropped = read(path, up_axis="auto", crop_min=(-1, -1, low + 0.1), crop_max=(1, 1, 1))
    assert 0 < cropped.n_points < auto.n_points and cropped.positions[:, 2].min() >= low + 0.1
    # a levelled scanner's file stays as it is
    ptx = read(shared_data / "ptx-libptx" / "points.ptx", up_axis="auto")
    assert "up_axis" not in ptx.metadata
    with pytest.raises(ValueError, match="up axis"):
        read(path, up_axis="sideways")


def test_resting_up_axis_stands_an_object_on_its_base(shared_data):
    """The Stanford bunny (a Y-up mesh) turned so that each file axis in turn is its up: the
    side it rests on is found every time. A sphere, a cube, a room, the theatre and a flat
    terrain tile give Z (no base flatter than Z's, or not a compact object)."""
    from addon.formats import read
    from tests.rooms import l_room_mesh

    bunny = read(shared_data / "stanford-bunny-mesh" / "bun_zipper_res2.ply").positions
    for axis in UP_AXES:
        made = bunny @ (up_rotation(axis).T @ up_rotation("Y")).T       # the bunny's up -> axis
        assert resting_up_axis(made) == axis
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(5000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    cube = rng.uniform(-1, 1, (5000, 3))
    cube[np.arange(5000), rng.integers(0, 3, 5000)] = rng.choice([-1.0, 1.0], 5000)
    xy = rng.uniform(0, 100, (5000, 2))
    terrain = np.c_[xy, 5 * np.sin(xy[:, 0] / 20) + 0.05 * xy[:, 1]]
    for points in (sphere, cube, l_room_mesh()[0], terrain, np.zeros((5, 3))):
        assert resting_up_axis(points) == "Z"
    # read(up_axis="auto"): one range scan, no turntable to tell from, stands on its base;
    # a levelled scanner's file is never guessed at
    one = read(shared_data / "stanford-bunny-range" / "bun000.ply", up_axis="auto")
    assert one.metadata["up_axis"] == "Y"
    assert "up_axis" not in read(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57", up_axis="auto").metadata
