"""Small rigid-transform helpers shared by the bag reader and writer (numpy, float64).

Quaternions are ROS-ordered ``(x, y, z, w)``; transforms are 4x4 ``T_target_source`` matrices
(``p_target = T_target_source @ p_source``), as everywhere in bevloc.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..types import wrap_angle

__all__ = [
    "quat_to_matrix",
    "matrix_to_quat",
    "make_transform",
    "invert",
    "yaw_of",
    "se2_to_matrix",
    "as_transform",
]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion ``(x, y, z, w)``; normalised first."""
    q = np.asarray(q, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise InvalidValueError(f"quaternion: expected a finite non-zero (x, y, z, w), got {q.tolist()}")
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (3, 3) (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    qa = np.asarray(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    return -qa if qa[3] < 0 else qa


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (``T_b_a`` from ``T_a_b``)."""
    R = T[:3, :3]
    return make_transform(R.T, -R.T @ T[:3, 3])


def yaw_of(R: np.ndarray) -> float:
    """Heading (rad, CCW about +z, in (-pi, pi]) of a rotation matrix: atan2(R[1, 0], R[0, 0])."""
    return float(wrap_angle(np.arctan2(R[1, 0], R[0, 0])))  # atan2(-0.0, -1) is -pi


def se2_to_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 transform of a planar pose ``[x, y, yaw]`` (z = 0, no roll/pitch)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


def as_transform(pose: np.ndarray | list | tuple, name: str) -> np.ndarray:
    """Accept a 4x4 rigid transform or an SE(2) ``(x, y, yaw)``; return a checked 4x4 float64."""
    a = np.asarray(pose, dtype=np.float64)
    if a.shape == (3,):
        if not np.all(np.isfinite(a)):
            raise InvalidValueError(f"{name}: expected finite (x, y, yaw), got {a.tolist()}")
        return se2_to_matrix(*a)
    if a.shape != (4, 4):
        raise ShapeError(f"{name}: expected shape (4, 4) or (3,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidValueError(f"{name}: transform contains NaN/inf")
    R = a[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0 or not np.allclose(
        a[3], [0, 0, 0, 1]
    ):
        raise InvalidValueError(f"{name}: not a rigid transform (rotation block not orthonormal or bad last row)")
    return a
