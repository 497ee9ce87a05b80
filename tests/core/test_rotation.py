"""Rotation maths (w, x, y, z quaternions): round trips, known rotations, the (x, y, z, w) reorder."""

import numpy as np

from addon.core.rotation import (make_continuous, matrix_to_quaternion, matrix_to_quaternions,
                                 quaternion_to_matrix, quaternions_to_matrices, xyzw_to_wxyz)


def test_quaternion_matrix_round_trip():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    back = matrix_to_quaternions(quaternions_to_matrices(q))
    assert np.abs(np.abs(np.einsum("ij,ij->i", q, back)) - 1).max() < 1e-12


def test_quaternion_of_known_rotations():
    np.testing.assert_allclose(matrix_to_quaternion(np.eye(3)), [1, 0, 0, 0])
    half = np.sqrt(0.5)
    rz90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(matrix_to_quaternion(rz90), [half, 0, 0, half])
    rx180 = np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(np.abs(matrix_to_quaternion(rx180)), [0, 1, 0, 0], atol=1e-12)
    # w >= 0 whatever branch of Shepperd's method ran
    rng = np.random.default_rng(1)
    for q in rng.normal(size=(50, 4)):
        assert matrix_to_quaternion(quaternion_to_matrix(q))[0] >= 0


def test_quaternion_matrix_is_a_rotation_and_xyzw_reorders():
    rng = np.random.default_rng(0)
    r = quaternion_to_matrix(rng.normal(size=4))          # any length: normalised first
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    q = xyzw_to_wxyz([0, 0, np.sin(0.5), np.cos(0.5)])    # 1 radian about z, stored x, y, z, w
    np.testing.assert_allclose(q, [np.cos(0.5), 0, 0, np.sin(0.5)])
    np.testing.assert_allclose(quaternion_to_matrix(q)[:2, :2],
                               [[np.cos(1), -np.sin(1)], [np.sin(1), np.cos(1)]])


def test_make_continuous_flips_to_the_short_way():
    q = np.array([[1.0, 0, 0, 0], [-0.99, -0.1, 0, 0], [0.98, 0.2, 0, 0]])
    out = make_continuous(q)
    assert (np.einsum("ij,ij->i", out[1:], out[:-1]) > 0).all()
    np.testing.assert_array_equal(np.abs(out), np.abs(q))
