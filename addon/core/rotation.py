"""Rotations as unit quaternions in (w, x, y, z) order, and 3x3 rotation matrices.

The one home of the core's rotation maths. Conventions, everywhere in ScanReel:

* a quaternion is a (4,) or (k, 4) float64 array **(w, x, y, z)**: scalar part first, as Blender's
  ``mathutils.Quaternion``, the E57 ``pose.rotation`` and camera-path JSON store it. Files that
  store (x, y, z, w) (Stanford ``.conf``, glTF) reorder with :func:`xyzw_to_wxyz` at the reader;
* a rotation matrix acts on column vectors, ``p_world = R @ p_local``, and is (3, 3) or (k, 3, 3);
* q and -q are the same rotation. :func:`matrix_to_quaternion` returns the one with ``w >= 0``;
  :func:`make_continuous` picks signs along a sequence so interpolation takes the short way.

Shepperd 1978 (matrix -> quaternion, branching on the largest component); Shoemake 1985
(quaternion curves).
"""

from __future__ import annotations

import numpy as np


def xyzw_to_wxyz(q) -> np.ndarray:
    """Reorder (..., 4) quaternions from (x, y, z, w) to (w, x, y, z): a new float64 array."""
    q = np.asarray(q, np.float64)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def matrix_to_quaternions(matrices: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rotation matrices (column vectors) -> (k, 4) unit quaternions (w, x, y, z).

    Shepperd's method: branch on the largest of w, x, y, z to avoid dividing by a small number.
    """
    m = np.asarray(matrices, np.float64).reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((len(m), 4))
    for c in range(4):
        sel = pick == c
        if not sel.any():
            continue
        s = m[sel]
        if c == 0:
            r = np.sqrt(1.0 + tr[sel]) * 2
            q[sel] = np.stack([0.25 * r, (s[:, 2, 1] - s[:, 1, 2]) / r,
                               (s[:, 0, 2] - s[:, 2, 0]) / r, (s[:, 1, 0] - s[:, 0, 1]) / r], 1)
        elif c == 1:
            r = np.sqrt(1.0 + s[:, 0, 0] - s[:, 1, 1] - s[:, 2, 2]) * 2
            q[sel] = np.stack([(s[:, 2, 1] - s[:, 1, 2]) / r, 0.25 * r,
                               (s[:, 0, 1] + s[:, 1, 0]) / r, (s[:, 0, 2] + s[:, 2, 0]) / r], 1)
        elif c == 2:
            r = np.sqrt(1.0 + s[:, 1, 1] - s[:, 0, 0] - s[:, 2, 2]) * 2
            q[sel] = np.stack([(s[:, 0, 2] - s[:, 2, 0]) / r, (s[:, 0, 1] + s[:, 1, 0]) / r,
                               0.25 * r, (s[:, 1, 2] + s[:, 2, 1]) / r], 1)
        else:
            r = np.sqrt(1.0 + s[:, 2, 2] - s[:, 0, 0] - s[:, 1, 1]) * 2
            q[sel] = np.stack([(s[:, 1, 0] - s[:, 0, 1]) / r, (s[:, 0, 2] + s[:, 2, 0]) / r,
                               (s[:, 1, 2] + s[:, 2, 1]) / r, 0.25 * r], 1)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quaternions_to_matrices(q: np.ndarray) -> np.ndarray:
    """(k, 4) quaternions (w, x, y, z) -> (k, 3, 3) rotation matrices (column vectors)."""
    q = np.asarray(q, np.float64).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], 1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], 1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1),
    ], 1)


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so consecutive rows have a non-negative dot product.

    q and -q are the same rotation, but a curve through both spins the camera the long way
    round (the "flip"). Returns a new (k, 4) array.
    """
    q = np.array(q, np.float64).reshape(-1, 4)
    if len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    # The sign of row i relative to row 0 is the product of the sign changes before it.
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * signs[:, None]


def matrix_to_quaternion(rotation) -> np.ndarray:
    """(3, 3) rotation matrix -> (4,) float64 unit quaternion (w, x, y, z) with ``w >= 0``."""
    q = matrix_to_quaternions(np.asarray(rotation, np.float64)[None])[0]
    return q if q[0] >= 0 else -q


def quaternion_to_matrix(q) -> np.ndarray:
    """(4,) quaternion (w, x, y, z), any non-zero length -> (3, 3) float64 rotation matrix."""
    return quaternions_to_matrices(np.asarray(q, np.float64)[None])[0]


def rotation_vector_to_matrix(rotation_vector) -> np.ndarray:
    """(3,) rotation vector (axis times angle in radians) -> (3, 3) float64 rotation matrix.

    Rodrigues' formula, with its series near zero so tiny ICP steps stay exact.
    """
    w = np.asarray(rotation_vector, np.float64).reshape(3)
    angle = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-8:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + np.sin(angle) / angle * k + (1.0 - np.cos(angle)) / angle ** 2 * (k @ k)


def matrix_to_rotation_vector(rotation) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) rotation vector (axis times angle, angle in [0, pi])."""
    q = matrix_to_quaternion(rotation)
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-12:
        return 2.0 * q[1:]
    return q[1:] / s * (2.0 * np.arctan2(s, q[0]))


def rotation_angle(rotation) -> float:
    """Angle in radians (0..pi) of a (3, 3) rotation matrix, accurate near zero."""
    return float(np.linalg.norm(matrix_to_rotation_vector(rotation)))
