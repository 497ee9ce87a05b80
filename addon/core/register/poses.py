"""Pose helpers shared by the registration modules: (4, 4) float64 rigid poses mapping column
vectors, ``p_common = pose[:3, :3] @ p_local + pose[:3, 3]``, and small motions ``xi`` (6,) =
(rotation vector, translation)."""

from __future__ import annotations

import math

import numpy as np

from .. import rotation


# --------------------------------------------------------------------------------------------
# Small pose helpers


def make_pose(rotation_matrix=None, translation=None) -> np.ndarray:
    """(4, 4) float64 pose from a (3, 3) rotation and a (3,) translation (identity by default)."""
    pose = np.eye(4)
    if rotation_matrix is not None:
        pose[:3, :3] = rotation_matrix
    if translation is not None:
        pose[:3, 3] = translation
    return pose


def invert_pose(pose) -> np.ndarray:
    """Inverse of a rigid (4, 4) pose."""
    pose = np.asarray(pose, np.float64)
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def pose_difference(a, b) -> tuple[float, float]:
    """(translation in metres, rotation in degrees) of ``b @ inverse(a)``: how far b is from a.

    The translation is that of the relative motion, i.e. how far the frame origin moves.
    """
    delta = np.asarray(b, np.float64) @ invert_pose(a)
    return float(np.linalg.norm(delta[:3, 3])), math.degrees(rotation.rotation_angle(delta[:3, :3]))


def _exp_pose(xi) -> np.ndarray:
    """(4, 4) pose of a small motion xi = (rotation vector (3,), translation (3,))."""
    return make_pose(rotation.rotation_vector_to_matrix(xi[:3]), xi[3:])


def _log_pose(pose) -> np.ndarray:
    """(6,) (rotation vector, translation) of a pose; the inverse of :func:`_exp_pose`."""
    return np.concatenate([rotation.matrix_to_rotation_vector(pose[:3, :3]), pose[:3, 3]])



def _thin(points, max_points, rng):
    """At most max_points rows of (n, 3) points, drawn without replacement."""
    if len(points) <= max_points:
        return points
    return points[rng.choice(len(points), max_points, replace=False)]
