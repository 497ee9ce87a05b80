"""A look-at camera passing over its target turns smoothly: no 180-degree roll in one frame."""

import numpy as np
import pytest

from addon.core import camera_path as cp
from addon.core.rotation import quaternions_to_matrices


def _roll_steps(samples):
    matrices = quaternions_to_matrices(samples.rotations)
    right, forward = matrices[:, :, 0], -matrices[:, :, 2]
    angle, _ = cp._roll_angles(forward[1:], right[:-1], right[1:])
    return np.degrees(np.abs(angle))


@pytest.mark.parametrize("side", [0.0, 0.01, 0.1, 0.5])
def test_passing_over_the_target_rolls_at_most_the_limit_per_frame(side):
    doc = {"scanreel_camera_path": 1, "interpolation": "LINEAR", "keyframes": [
        {"frame": 1, "location": [-5, side, 3], "look_at": [0, 0, 0]},
        {"frame": 81, "location": [5, side, 3], "look_at": [0, 0, 0]}]}
    samples = cp.sample_path(cp.parse_path(doc))
    assert np.isfinite(samples.rotations).all()
    steps = _roll_steps(samples)
    assert steps.max() <= cp.SUDDEN_ROLL_PER_FRAME + 1e-6     # was 180 in one frame
    # and it does turn back upright afterwards: the last frame's x axis is level again
    right = quaternions_to_matrices(samples.rotations[-1:])[0, :, 0]
    assert abs(right[2]) < 1e-6
    # the view still looks exactly at the target
    forward = -quaternions_to_matrices(samples.rotations)[:, :, 2]
    to_target = -samples.locations / np.linalg.norm(samples.locations, axis=1, keepdims=True)
    np.testing.assert_allclose(forward, to_target, atol=1e-9)


def test_ordinary_shot_keeps_a_level_horizon():
    doc = {"scanreel_camera_path": 1, "keyframes": [
        {"frame": 1, "location": [0, -10, 2], "look_at": [0, 0, 1]},
        {"frame": 30, "location": [10, 0, 3], "look_at": [0, 0, 1]},
        {"frame": 60, "location": [0, 10, 2], "look_at": [0, 0, 1]}]}
    samples = cp.sample_path(cp.parse_path(doc))
    right = quaternions_to_matrices(samples.rotations)[:, :, 0]
    assert np.abs(right[:, 2]).max() < 1e-9


def test_sparse_frames_scale_the_limit_with_the_frame_step():
    doc = {"scanreel_camera_path": 1, "interpolation": "LINEAR", "keyframes": [
        {"frame": 1, "location": [-5, 0.2, 3], "look_at": [0, 0, 0]},
        {"frame": 81, "location": [5, 0.2, 3], "look_at": [0, 0, 0]}]}
    path = cp.parse_path(doc)
    sparse = cp.sample_path(path, np.arange(1, 82, 4))
    assert _roll_steps(sparse).max() <= 4 * cp.SUDDEN_ROLL_PER_FRAME + 1e-6
