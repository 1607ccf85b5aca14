"""Statics of the platform: the axial force in each leg under an external wrench (pure numpy).

Conventions (docs/conditions.md, "Gravity direction"): the elevation axis is the
base frame's x axis; gravity in the base frame is
``g(el) = -[0, cos el, sin el]`` (unit vector): along ``-z_base`` at elevation
90 deg, along ``-y_base`` at 0 deg. A payload's centre of mass is given in the
platform frame (mm), its weight in newtons.

Leg i joins base joint ``b_i`` to platform joint ``p_i = t + R a_i`` along the
unit vector ``u_i = (p_i - b_i) / |p_i - b_i|``. With ``f_i`` the force leg i
exerts on the platform along ``u_i`` (positive: the leg pushes, compression),
the platform is in equilibrium when

    sum_i f_i u_i + F = 0,   sum_i (p_i - t) x f_i u_i + M = 0,

``[F; M]`` the external wrench about the platform origin ``t`` (base-frame
axes). A leg of axial compliance ``c_i`` (mm/N) then shortens by ``c_i f_i``.
"""

from __future__ import annotations

import numpy as np

from kinematics.geometry import Geometry
from kinematics.inverse import leg_vectors
from kinematics.parameters import STATICS_ARM_MM
from kinematics.rotations import rpy_to_matrix

STANDARD_GRAVITY = 9.80665  # m/s^2


def gravity_direction(elevation_deg: np.ndarray) -> np.ndarray:
    """(N, 3) unit gravity direction in the base frame at elevations (N,) deg (module docstring)."""
    el = np.deg2rad(np.atleast_1d(np.asarray(elevation_deg, dtype=float)))
    return -np.stack([np.zeros_like(el), np.cos(el), np.sin(el)], axis=1)


def wrench_matrix(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """(N, 6, 6) ``A`` whose column i is leg i's unit wrench ``[u_i; (p_i - t) x u_i]`` on the platform.

    Args:
        geometry: the machine (joints in mm).
        poses: (N, 6) poses (mm, rad).
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    L = leg_vectors(geometry, q)  # (N, 6, 3): p_i - b_i
    u = L / np.linalg.norm(L, axis=-1, keepdims=True)
    arm = np.einsum("njk,ik->nij", rpy_to_matrix(q[:, 3:]), geometry.platform_joints)  # p_i - t
    return np.concatenate([u, np.cross(arm, u)], axis=2).transpose(0, 2, 1)


def leg_forces(geometry: Geometry, poses: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """(N, 6) axial leg forces (positive: compression) balancing external wrenches.

    Args:
        geometry: the machine.
        poses: (N, 6) poses (mm, rad).
        wrench: (N, 6) or (6,) ``[F (N), M (N mm)]`` on the platform about its origin, base-frame axes.

    Returns:
        (N, 6) forces in newtons, ``f = -A^-1 w`` (:func:`wrench_matrix`).
    """
    A = wrench_matrix(geometry, poses)
    w = np.broadcast_to(np.asarray(wrench, dtype=float), (A.shape[0], 6))
    return -np.linalg.solve(A, w[:, :, None])[:, :, 0]


def payload_wrench(
    poses: np.ndarray, elevation_deg: np.ndarray, mass_kg: float, center_of_mass_mm: np.ndarray
) -> np.ndarray:
    """(N, 6) the weight's wrench ``[F (N); M (N mm)]`` about the platform origin, base-frame axes.

    Args:
        poses: (N, 6) poses (mm, rad): the centre of mass turns with the platform.
        elevation_deg: (N,) or scalar elevation, deg.
        mass_kg: the payload's mass.
        center_of_mass_mm: (3,) in the platform frame.
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    g = np.broadcast_to(gravity_direction(elevation_deg), (q.shape[0], 3))
    F = mass_kg * STANDARD_GRAVITY * g
    arm = rpy_to_matrix(q[:, 3:]) @ np.asarray(center_of_mass_mm, dtype=float)
    return np.concatenate([F, np.cross(arm, F)], axis=1)


def load_basis(geometry: Geometry, poses: np.ndarray, elevation_deg: np.ndarray) -> np.ndarray:
    """(N, 6, 4) leg forces (N) per unit of ``[m g, m g c_x, m g c_y, m g c_z]`` (kg m/s^2, kg m/s^2 mm).

    The leg forces of any payload are linear in its mass and first moment: for mass m at
    ``c`` (platform frame, mm), ``f = basis @ [m g, m g c]`` / g-free. Column 0 is a unit weight
    at the platform origin; column 1 + j the moment of a unit weight at the platform's unit
    offset along axis j.
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    out = np.empty((q.shape[0], 6, 4))
    out[:, :, 0] = leg_forces(geometry, q, payload_wrench(q, elevation_deg, 1.0 / STANDARD_GRAVITY, np.zeros(3)))
    for j in range(3):
        offset = np.eye(3)[j]
        full = payload_wrench(q, elevation_deg, 1.0 / STANDARD_GRAVITY, offset)
        full[:, :3] = 0.0  # the moment part only
        out[:, :, 1 + j] = leg_forces(geometry, q, full)
    return out


N_STATICS = 4  # coefficients per leg: weight and its first moment (3)


def statics_features(geometry: Geometry, poses: np.ndarray, elevation_deg: np.ndarray) -> np.ndarray:
    """(N, 6, 4) the pose-dependent part of the leg forces per unit payload (the ``gravity-statics`` term).

    ``load_basis(q, el) - load_basis(home, el)`` with the moment columns per unit weight at
    :data:`STATICS_ARM_MM`: dimensionless (N per N of weight). At the home pose it is zero at every
    elevation, so the per-leg gravity curve holds the sag at home and this term only how it changes with
    the pose. Leg i's length change is ``features[n, i] @ s_i`` with ``s_i = -c_i m g [1, c / 1 m]`` (mm).

    Args:
        geometry: the machine (joints in mm); the nominal in calibration.
        poses: (N, 6) poses (mm, rad) at which the forces are taken.
        elevation_deg: (N,) elevations, deg.
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    el = np.broadcast_to(np.asarray(elevation_deg, dtype=float), (q.shape[0],))
    at_pose = load_basis(geometry, q, el)
    at_home = load_basis(geometry, np.tile(geometry.home_pose, (q.shape[0], 1)), el)
    out = at_pose - at_home
    out[:, :, 1:] *= STATICS_ARM_MM
    return out
