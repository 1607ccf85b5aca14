"""Analytic Jacobians of the commanded leg lengths.

Poses are [x, y, z (mm), roll, pitch, yaw (rad)] with ``R = Rz Ry Rx``.
With the unit leg vector ``u_i = L_i / |L_i|``:

* ``dl_i/dt = u_i``; ``dl_i/droll = u_i . R (e_x x p_i)``,
  ``dl_i/dpitch = u_i . ((Rz e_y) x R p_i)``, ``dl_i/dyaw = u_i . (e_z x R p_i)``
  (mm/mm and mm/rad);
* per leg, with respect to its 7 parameters [dp_i (platform frame), dl_i, db_i]:
  ``[u_i^T R, -1, -u_i^T]`` (mm/mm), the exact derivative of paper eq. 24.

Everything is divided by the leg's length scale (1 but for the 48-parameter model).
"""

from __future__ import annotations

import numpy as np

from kinematics.geometry import N_LEGS, N_PARAMS, PARAMS_PER_LEG, Geometry
from kinematics.inverse import leg_vectors
from kinematics.rotations import rpy_to_matrix


def _unit_legs(geometry: Geometry, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    L = leg_vectors(geometry, q)
    u = L / np.linalg.norm(L, axis=-1, keepdims=True)
    return q, u


def dl_dq(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """Jacobian of the six commanded leg lengths with respect to the pose.

    Args:
        geometry: the model.
        poses: (N, 6) poses (mm, rad); a (6,) pose is treated as N = 1.

    Returns:
        (N, 6, 6): row i = leg i, columns [x, y, z (mm/mm), roll, pitch, yaw (mm/rad)].
    """
    q, u = _unit_legs(geometry, poses)
    R = rpy_to_matrix(q[:, 3:])
    Rp = np.einsum("njk,ik->nij", R, geometry.platform_joints)  # (N, 6, 3)
    yaw = q[:, 5]
    ey_world = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=-1)  # Rz e_y
    ex_cross_p = np.cross(np.array([1.0, 0.0, 0.0]), geometry.platform_joints)  # (6, 3)
    J = np.empty((q.shape[0], N_LEGS, 6))
    J[:, :, 0:3] = u
    J[:, :, 3] = np.einsum("nik,nkj,ij->ni", u, R, ex_cross_p)
    J[:, :, 4] = np.einsum("nik,nik->ni", u, np.cross(ey_world[:, None, :], Rp))
    J[:, :, 5] = np.einsum("nik,nik->ni", u, np.cross(np.array([0.0, 0.0, 1.0]), Rp))
    return J / geometry.length_scales[None, :, None]


def dl_dleg_parameters(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """Per-leg Jacobian of each leg length with respect to its own 7 parameters.

    Args:
        geometry: the model at which to differentiate.
        poses: (N, 6) poses (mm, rad).

    Returns:
        (N, 6, 7): ``[dl_i/ddp_i (3), dl_i/ddl_i, dl_i/ddb_i (3)]`` in mm/mm.
    """
    q, u = _unit_legs(geometry, poses)
    R = rpy_to_matrix(q[:, 3:])
    G = np.empty((q.shape[0], N_LEGS, PARAMS_PER_LEG))
    G[:, :, 0:3] = np.einsum("nik,nkj->nij", u, R)
    G[:, :, 3] = -1.0
    G[:, :, 4:7] = -u
    return G / geometry.length_scales[None, :, None]


def dl_dtheta(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """Jacobian of the six leg lengths with respect to all 42 parameters.

    Args:
        geometry: the model at which to differentiate.
        poses: (N, 6) poses (mm, rad).

    Returns:
        (N, 6, 42), block diagonal: leg i depends only on parameters 7i..7i+6.
    """
    G = dl_dleg_parameters(geometry, poses)
    J = np.zeros((G.shape[0], N_LEGS, N_PARAMS))
    for i in range(N_LEGS):
        J[:, i, PARAMS_PER_LEG * i : PARAMS_PER_LEG * (i + 1)] = G[:, i, :]
    return J
