"""Rigid transforms as 4x4 homogeneous matrices, with the conversions the project needs.

A transform is named for what it maps: ``T_base_tool0`` maps points in ``tool0`` to ``base`` (it
is the pose of ``tool0`` in ``base``). Rotations convert between matrices, unit quaternions
``(x, y, z, w)`` (ROS order) and rotation vectors (axis * angle, UR's ``rx, ry, rz``).
Pure numpy so that ``formats`` (the pose interpolation of the reader) and every package above it
share one implementation.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

from formats.errors import AuscultError

Matrix: TypeAlias = npt.NDArray[np.float64]
Vector: TypeAlias = npt.NDArray[np.float64]

_ORTHO_TOL = 1e-6
_SMALL_ANGLE = 1e-9


def check_transform(T: npt.ArrayLike, *, name: str = "transform") -> Matrix:
    """Return ``T`` as a float64 4x4 rigid transform, or raise naming what is wrong.

    Parameters
    ----------
    T : array_like, shape (4, 4)
        Candidate homogeneous transform.
    name : str
        Used in the error message, e.g. ``"T_tool0_camera"``.

    """
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4):
        raise AuscultError(f"{name} must be a 4x4 matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise AuscultError(f"{name} contains non-finite values")
    if not np.allclose(M[3], (0.0, 0.0, 0.0, 1.0), atol=_ORTHO_TOL):
        raise AuscultError(f"{name} last row must be [0, 0, 0, 1], got {M[3].tolist()}")
    R = M[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > _ORTHO_TOL or np.linalg.det(R) < 0:
        raise AuscultError(
            f"{name} rotation is not orthonormal (max |R^T R - I| = {err:.2e}, "
            f"det = {np.linalg.det(R):.6f}); re-orthonormalise it or check its source"
        )
    return M


def make_transform(R: npt.ArrayLike, t: npt.ArrayLike) -> Matrix:
    """Build a 4x4 transform from a 3x3 rotation and a translation of shape (3,)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert(T: npt.ArrayLike) -> Matrix:
    """Inverse of a rigid transform (``T_b_a`` from ``T_a_b``) without a general matrix inverse."""
    M = np.asarray(T, dtype=np.float64)
    R = M[:3, :3]
    return make_transform(R.T, -R.T @ M[:3, 3])


def skew(v: npt.ArrayLike) -> Matrix:
    """Cross-product matrix of a 3-vector: ``skew(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotvec_to_matrix(rotvec: npt.ArrayLike) -> Matrix:
    """Rotation matrix from a rotation vector (Rodrigues' formula)."""
    r = np.asarray(rotvec, dtype=np.float64).reshape(3)
    angle = float(np.linalg.norm(r))
    if angle < _SMALL_ANGLE:
        return np.eye(3) + skew(r)
    K = skew(r / angle)
    return np.eye(3) + float(np.sin(angle)) * K + (1.0 - float(np.cos(angle))) * (K @ K)


def matrix_to_rotvec(R: npt.ArrayLike) -> Vector:
    """Rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix."""
    return quaternion_to_rotvec(matrix_to_quaternion(R))


def quaternion_to_rotvec(q: npt.ArrayLike) -> Vector:
    """Rotation vector of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = _normalised_quaternion(q)
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    s = float(np.sqrt(x * x + y * y + z * z))
    if s < _SMALL_ANGLE:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z], dtype=np.float64)
    scale = 2.0 * float(np.arctan2(s, w)) / s
    return np.array([x * scale, y * scale, z * scale], dtype=np.float64)


def matrix_to_quaternion(R: npt.ArrayLike) -> Vector:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (Shepperd's method)."""
    M = np.asarray(R, dtype=np.float64)[:3, :3]
    trace = float(np.trace(M))
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array(
            [(M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s, s / 4]
        )
    else:
        i = int(np.argmax(np.diag(M)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + M[i, i] - M[j, j] - M[k, k], 0.0))
        q = np.empty(4)
        q[i] = s / 4
        q[j] = (M[j, i] + M[i, j]) / s
        q[k] = (M[k, i] + M[i, k]) / s
        q[3] = (M[k, j] - M[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quaternion_to_matrix(q: npt.ArrayLike) -> Matrix:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (normalised first)."""
    x, y, z, w = _normalised_quaternion(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_vector_to_matrix(pose: npt.ArrayLike) -> Matrix:
    """4x4 transform from UR's pose vector ``[x, y, z, rx, ry, rz]`` (metres, rotation vector)."""
    p = np.asarray(pose, dtype=np.float64).reshape(6)
    return make_transform(rotvec_to_matrix(p[3:]), p[:3])


def matrix_to_pose_vector(T: npt.ArrayLike) -> Vector:
    """UR's pose vector ``[x, y, z, rx, ry, rz]`` of a 4x4 transform."""
    M = np.asarray(T, dtype=np.float64)
    return np.concatenate([M[:3, 3], matrix_to_rotvec(M[:3, :3])])


def slerp(q0: npt.ArrayLike, q1: npt.ArrayLike, fraction: float) -> Vector:
    """Spherical linear interpolation between unit quaternions, along the shorter arc."""
    a = _normalised_quaternion(q0)
    b = _normalised_quaternion(q1)
    dot = float(a @ b)
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 1.0 - 1e-12:
        out = a + fraction * (b - a)
        return out / float(np.linalg.norm(out))
    theta = float(np.arccos(dot))
    wa = float(np.sin((1 - fraction) * theta))
    wb = float(np.sin(fraction * theta))
    out = (wa * a + wb * b) / float(np.sin(theta))
    return out / float(np.linalg.norm(out))


def interpolate_transform(T0: npt.ArrayLike, T1: npt.ArrayLike, fraction: float) -> Matrix:
    """Pose between two transforms: linear in translation, slerp in rotation."""
    A = np.asarray(T0, dtype=np.float64)
    B = np.asarray(T1, dtype=np.float64)
    q = slerp(matrix_to_quaternion(A), matrix_to_quaternion(B), fraction)
    t = A[:3, 3] + fraction * (B[:3, 3] - A[:3, 3])
    return make_transform(quaternion_to_matrix(q), t)


def rotation_angle(R: npt.ArrayLike) -> float:
    """Angle in radians of a rotation matrix (e.g. of ``R_a.T @ R_b`` for an error)."""
    M = np.asarray(R, dtype=np.float64)[:3, :3]
    return float(np.arccos(np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0)))


def transform_points(T: npt.ArrayLike, points: npt.ArrayLike) -> Matrix:
    """Apply a 4x4 transform to points of shape (N, 3)."""
    M = np.asarray(T, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return P @ M[:3, :3].T + M[:3, 3]


def _normalised_quaternion(q: npt.ArrayLike) -> Vector:
    v = np.asarray(q, dtype=np.float64).reshape(4)
    n = float(np.linalg.norm(v))
    if n < _SMALL_ANGLE or not np.isfinite(n):
        raise AuscultError(
            f"quaternion {v.tolist()} has no direction; expected a unit (x, y, z, w)"
        )
    return v / n
