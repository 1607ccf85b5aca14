"""Inverse kinematics: poses -> leg vectors and commanded leg lengths.

``L_i = t + R p_i - b_i`` (paper eq. 2), commanded length
``l_i = (|L_i| - length_offset_i) / length_scale_i`` (scales are 1 but for the
48-parameter model). Poses are (N, 6) [x, y, z (mm), roll, pitch,
yaw (rad)], ZYX convention (see :mod:`kinematics.rotations`).
"""

from __future__ import annotations

import numpy as np

from kinematics.geometry import Geometry
from kinematics.rotations import rpy_to_matrix


def leg_vectors(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """Leg vectors from base joint to platform joint, in the base frame.

    Args:
        geometry: the model.
        poses: (N, 6) or (6,) poses (mm, rad).

    Returns:
        (N, 6, 3) or (6, 3) vectors ``L_i`` in mm.
    """
    q = np.asarray(poses, dtype=float)
    R = rpy_to_matrix(q[..., 3:])
    rotated = np.einsum("...jk,ik->...ij", R, geometry.platform_joints)
    return q[..., None, :3] + rotated - geometry.base_joints


def leg_lengths(geometry: Geometry, poses: np.ndarray) -> np.ndarray:
    """Commanded leg lengths that put the model at ``poses``.

    Args:
        geometry: the model.
        poses: (N, 6) or (6,) poses (mm, rad).

    Returns:
        (N, 6) or (6,) leg lengths ``(|L_i| - length_offset_i) / length_scale_i`` in mm.
    """
    L = leg_vectors(geometry, poses)
    return (np.sqrt(np.einsum("...k,...k->...", L, L)) - geometry.length_offsets) / geometry.length_scales


def leg_lengths_at(
    geometry: Geometry, poses: np.ndarray, terms=None, conditions: np.ndarray | None = None
) -> np.ndarray:
    """Commanded leg lengths that put the model at ``poses`` at operating conditions.

    Args:
        geometry: the model (for a calibration with condition terms: ``result.model``, its reference conditions).
        poses: (N, 6) poses (mm, rad).
        terms: the model's :class:`kinematics.conditions.ConditionTerms` (``result.condition_terms``), or None.
        conditions: (2,) or (N, 2) [elevation deg, temperature C]; None commands at the reference conditions.

    Returns:
        (N, 6) leg lengths, mm (:func:`leg_lengths` when ``terms`` is None).
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    static = leg_lengths(geometry, poses)
    if terms is None:
        return static
    return terms.commands_from_static(geometry, static, terms.broadcast(conditions, poses.shape[0]), poses)
