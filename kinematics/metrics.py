"""Accuracy metrics (docs/formats.md, accuracy protocol): position error norm and geodesic angle.

Poses are (N, 6) [x, y, z (mm), roll, pitch, yaw (rad)]. The paper's validation:
the model commands legs for a target pose by IK, the true machine's FK gives
the reached pose; the error is reached vs target.
"""

from __future__ import annotations

import numpy as np

from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.inverse import leg_lengths_at
from kinematics.rotations import geodesic_angle, rpy_to_matrix


def pose_errors(poses_a: np.ndarray, poses_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose position error norm (mm) and geodesic orientation error (rad).

    Args:
        poses_a, poses_b: (N, 6) poses (mm, rad).

    Returns:
        ((N,) mm, (N,) rad).
    """
    a = np.atleast_2d(poses_a)
    b = np.atleast_2d(poses_b)
    position = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    angle = geodesic_angle(rpy_to_matrix(a[:, 3:]), rpy_to_matrix(b[:, 3:]))
    return position, angle


def commanded_pose_errors(model: Geometry, truth: Geometry, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Errors of poses reached by the true machine when ``model`` commands ``targets``.

    Args:
        model: the geometry used to command (IK).
        truth: the real machine (FK).
        targets: (N, 6) target poses (mm, rad).

    Returns:
        ((N,) position error mm, (N,) orientation error rad); NaN where the
        true machine's FK did not converge.
    """
    return commanded_pose_errors_at(model, None, truth, None, targets)


def summarize(position_mm: np.ndarray, angle_rad: np.ndarray) -> dict[str, dict[str, float]]:
    """The ``validation`` block's figures: mean and max of position (mm) and orientation (deg)."""
    deg = np.rad2deg(angle_rad)
    return {
        "position_mm": {"mean": float(np.mean(position_mm)), "max": float(np.max(position_mm))},
        "orientation_deg": {"mean": float(np.mean(deg)), "max": float(np.max(deg))},
        "n_poses": int(np.size(position_mm)),
    }


def commanded_pose_errors_at(
    model: Geometry,
    model_terms,
    truth: Geometry,
    truth_terms,
    targets: np.ndarray,
    conditions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`commanded_pose_errors` at operating conditions (:mod:`kinematics.conditions`).

    Args:
        model, model_terms: the geometry and condition terms that command (terms None: a static model).
        truth, truth_terms: the real machine and its condition terms (None: it has none).
        targets: (N, 6) target poses (mm, rad).
        conditions: (N, 2) or (2,) [elevation deg, temperature C] at which each target is commanded;
            None only when neither side has condition terms.

    Returns:
        ((N,) position error mm, (N,) orientation error rad); NaN where the FK did not converge.
    """
    if conditions is None and (model_terms is not None or truth_terms is not None):
        raise ValueError("conditions: required when the model or the truth has condition terms")
    commands = leg_lengths_at(model, targets, model_terms, conditions)
    effective = commands
    if truth_terms is not None:
        effective = truth_terms.static_from_commands(truth, commands, truth_terms.broadcast(conditions, len(targets)))
    reached = forward_kinematics(truth, effective, initial=targets)
    return pose_errors(reached.poses, targets)
