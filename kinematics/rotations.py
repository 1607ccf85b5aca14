"""Rotations in the convention of docs/formats.md: ZYX Euler angles.

``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, the same matrix as
``gtsam.Rot3.Ypr(yaw, pitch, roll)`` and scipy's ``Rotation.from_euler("ZYX",
[yaw, pitch, roll])``. Angles are radians inside this package; degrees only at
the JSON/CLI edges. Every function is vectorised over a leading axis.
"""

from __future__ import annotations

import numpy as np


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrices from roll, pitch, yaw.

    Args:
        rpy: (..., 3) angles [roll, pitch, yaw] in radians.

    Returns:
        (..., 3, 3) rotation matrices ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
    """
    rpy = np.asarray(rpy, dtype=float)
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.empty((*rpy.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw of rotation matrices (inverse of :func:`rpy_to_matrix`).

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) [roll, pitch, yaw] in radians, pitch in [-pi/2, pi/2].
    """
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def geodesic_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of the relative rotation ``R_a^T R_b`` (geodesic distance on SO(3)).

    Uses ``atan2(sin, cos)`` of the relative rotation so that tiny angles keep
    full relative precision (``arccos`` of the trace loses it below ~1e-8 rad).

    Args:
        R_a, R_b: (..., 3, 3) rotation matrices (broadcastable).

    Returns:
        (...) angles in radians, in [0, pi].
    """
    rel = np.swapaxes(np.asarray(R_a, dtype=float), -1, -2) @ np.asarray(R_b, dtype=float)
    vee = np.stack(
        [
            rel[..., 2, 1] - rel[..., 1, 2],
            rel[..., 0, 2] - rel[..., 2, 0],
            rel[..., 1, 0] - rel[..., 0, 1],
        ],
        axis=-1,
    )
    sin_angle = 0.5 * np.linalg.norm(vee, axis=-1)
    cos_angle = 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin_angle, cos_angle)


def poses_deg_to_rad(poses_deg: np.ndarray) -> np.ndarray:
    """Convert (..., 6) poses [x, y, z (mm), roll, pitch, yaw (deg)] to radians."""
    q = np.array(poses_deg, dtype=float, copy=True)
    q[..., 3:] = np.deg2rad(q[..., 3:])
    return q


def poses_rad_to_deg(poses: np.ndarray) -> np.ndarray:
    """Convert (..., 6) poses [x, y, z (mm), roll, pitch, yaw (rad)] to degrees."""
    q = np.array(poses, dtype=float, copy=True)
    q[..., 3:] = np.rad2deg(q[..., 3:])
    return q


def quaternion_to_matrix(xyzw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices of unit quaternions (..., 4) ``[x, y, z, w]`` (scalar last, as scipy)."""
    q = np.asarray(xyzw, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R
