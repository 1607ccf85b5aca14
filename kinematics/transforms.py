"""Rigid transforms (SE(3)) as 4x4 homogeneous matrices, pure numpy.

Conventions: translations in mm, rotations as matrices; poses ``[x, y, z,
roll, pitch, yaw]`` (mm, rad) use the ZYX angles of :mod:`kinematics.rotations`.
Names say which frame maps to which: ``base_T_tracker`` maps tracker-frame
coordinates into the base frame, so ``base_T_platform = base_T_tracker @
tracker_T_target @ inv(platform_T_target)``. Every function is vectorised over
leading axes unless it says otherwise.
"""

from __future__ import annotations

import numpy as np

from kinematics.rotations import matrix_to_rpy, rpy_to_matrix


def pose_matrix(poses: np.ndarray) -> np.ndarray:
    """(..., 4, 4) homogeneous transforms of (..., 6) poses (mm, rad)."""
    q = np.asarray(poses, dtype=float)
    T = np.zeros((*q.shape[:-1], 4, 4))
    T[..., :3, :3] = rpy_to_matrix(q[..., 3:])
    T[..., :3, 3] = q[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_pose(T: np.ndarray) -> np.ndarray:
    """(..., 6) poses (mm, rad) of (..., 4, 4) transforms."""
    T = np.asarray(T, dtype=float)
    return np.concatenate([T[..., :3, 3], matrix_to_rpy(T[..., :3, :3])], axis=-1)


def invert(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) inverses of rigid transforms (exact: transpose of the rotation)."""
    T = np.asarray(T, dtype=float)
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def skew(v: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix of a (3,) vector: ``skew(a) @ b == a x b``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R minimising ``sum_k |a_k - R b_k|^2`` for (N, 3) vectors a, b (proper, det +1)."""
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def hand_eye(base_T_platform: np.ndarray, tracker_T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``base_T_tracker`` and ``platform_T_target`` (4x4) with ``P_k ~ X M_k Y^-1``.

    Args:
        base_T_platform: (N, 4, 4) platform poses P_k in the base frame (e.g. the nominal FK of the legs).
        tracker_T_target: (N, 4, 4) measured target poses M_k in the tracker frame.

    Pairs with the first sample give ``A Y = Y B`` (``A = P_0^-1 P_k``,
    ``B = M_0^-1 M_k``): the rotation of Y from the rotation vectors (Kabsch),
    its translation by least squares; then X averaged over the samples.
    Needs at least three samples with non-parallel rotation axes.
    """
    from scipy.spatial.transform import Rotation

    P, M = base_T_platform, tracker_T_target
    A = invert(P[0]) @ P[1:]
    B = invert(M[0]) @ M[1:]
    a = Rotation.from_matrix(A[:, :3, :3]).as_rotvec()
    b = Rotation.from_matrix(B[:, :3, :3]).as_rotvec()
    R_Y = kabsch(a, b)
    lhs = (A[:, :3, :3] - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ij,nj->ni", R_Y, B[:, :3, 3]) - A[:, :3, 3]).reshape(-1)
    t_Y = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    platform_T_target = np.eye(4)
    platform_T_target[:3, :3], platform_T_target[:3, 3] = R_Y, t_Y
    Xs = P @ platform_T_target @ invert(M)
    base_T_tracker = np.eye(4)
    base_T_tracker[:3, :3] = Rotation.from_matrix(Xs[:, :3, :3]).mean().as_matrix()
    base_T_tracker[:3, 3] = Xs[:, :3, 3].mean(axis=0)
    return base_T_tracker, platform_T_target
