"""Accuracy of a calibrated model on held-out samples.

Two figures: (1) ``measured``: FK of the measured legs with the model against
the measured pose (includes the measurement noise; needs no truth); (2) with a
truth, the paper's metric (SPEC section 6): the model commands the legs for the
target poses, the true machine's FK gives the reached pose.
"""

from __future__ import annotations

from typing import Any

from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.metrics import commanded_pose_errors, pose_errors, summarize
from kinematics.session import Session


def measured_errors(model: Geometry, session: Session) -> dict[str, Any]:
    """Summary of |FK(model, measured legs) - measured pose| over the session."""
    fk = forward_kinematics(model, session.leg_lengths, initial=session.poses)
    pos, ang = pose_errors(fk.poses, session.poses)
    out = summarize(pos[fk.converged], ang[fk.converged]) if fk.converged.any() else {}
    out["unreachable_samples"] = [int(i) for i in (~fk.converged).nonzero()[0]]
    return out


def to_base_frame(session: Session, registration: dict[str, Any] | None) -> Session:
    """A tracker-frame session mapped into the base frame with a Result's registration (X M Y^-1)."""
    if session.frame == "base":
        return session
    if not registration:
        raise InputError("frame", "a tracker-frame validation session needs a result with a registration")
    from dataclasses import replace

    import numpy as np

    from factors.registration import matrix_pose, pose_matrix

    def pose(key: str) -> np.ndarray:
        q = np.array(registration[key], dtype=float)
        return pose_matrix(np.r_[q[:3], np.deg2rad(q[3:])][None])[0]

    X, Y = pose("base_T_tracker"), pose("platform_T_target")
    poses = matrix_pose(X @ pose_matrix(session.poses) @ np.linalg.inv(Y))
    return replace(session, poses=poses, frame="base")


def validate_model(
    model: Geometry,
    nominal: Geometry,
    validation: Session,
    truth: Geometry | None = None,
    registration: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Validation block of a Result: the model's figures, the nominal's beside them.

    Returns:
        ``{"position_mm": {mean, max}, "orientation_deg": {mean, max}, "basis":
        "truth" | "measured", "nominal": {...}, "measured": {...}}``; the top
        level figures are the paper's metric when ``truth`` is given. A tracker-frame
        validation session is first mapped into the base frame with ``registration``.
    """
    validation = to_base_frame(validation, registration)
    measured = {"model": measured_errors(model, validation), "nominal": measured_errors(nominal, validation)}
    if truth is not None:
        model_fig = summarize(*commanded_pose_errors(model, truth, validation.poses))
        nominal_fig = summarize(*commanded_pose_errors(nominal, truth, validation.poses))
        return {**model_fig, "basis": "truth", "nominal": nominal_fig, "measured": measured}
    return {**measured["model"], "basis": "measured", "nominal": measured["nominal"], "measured": measured}
